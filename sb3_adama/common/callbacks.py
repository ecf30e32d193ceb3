"""Callbacks that make AdaMa's learning rates visible while training runs."""

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import TensorBoardOutputFormat

# Keys that end in an agent's name. SB3's stdout (and log file) table cuts keys to 36 characters and refuses two
# that cut to the same text (agents "walker_robot_0" and "walker_robot_1"): those keys go to the other outputs only.
PER_AGENT_PREFIXES = ("lr/actor/", "lr/actor_direction/", "adama/actor_contribution/", "train/learning_rate/actor/")
HUMAN_FORMATS = ("stdout", "log")


def excluded_formats(key: str, *others: str) -> tuple[str, ...]:
    """The outputs ``key`` is left out of: ``others``, and SB3's stdout table when the key names an agent."""
    return (*others, *HUMAN_FORMATS) if key.startswith(PER_AGENT_PREFIXES) else others


class LearningRateLogger(BaseCallback):
    """
    Log the learning rates (and AdaMa's contributions) every ``log_freq`` gradient steps.

    For MADDPG / DOP it records ``lr/critic`` (l_c), ``lr/actor_norm`` (||l_a||), ``lr/actor/<agent>`` (l_a_i),
    the normalised direction ``lr/actor_direction/<agent>`` (l_a_i / ||l_a||, the paper's Figures 4 and 5),
    ``adama/critic_contribution`` and ``adama/actor_contribution/<agent>`` (Figure 8b) when the controller
    uses them, ``adama/m`` once AdaMa has chosen it, and ``adama/critic_share`` (the critic's target share of the
    budget, before clipping) whenever AdaMa set one. For other SB3 algorithms (TD3, SAC, ...) it records
    their optimizers' rates as ``lr/<network>``.

    For MADDPG / DOP the model hands the logger the values of every controller step (every gradient step, or every
    ``policy_delay``-th with TD3's delay), also when one ``train()`` call makes several gradient steps (several env
    copies, ``gradient_steps > 1``): with a tensorboard log, each ``log_freq``-th of them is written, the steps of
    one ``train()`` call spread evenly over the env steps collected before it (x-axis: env steps). Other algorithms'
    rates are read after each ``train()`` call. The other outputs (csv, json; stdout without the keys that name an
    agent, which SB3's table could cut alike) get the latest values at SB3's usual dumps.

    :param log_freq: log every this many gradient steps
    :param verbose: verbosity level
    """

    def __init__(self, log_freq: int = 1, verbose: int = 0) -> None:
        super().__init__(verbose)
        if not isinstance(log_freq, (int, np.integer)) or isinstance(log_freq, bool) or log_freq < 1:
            raise ValueError(f"log_freq must be an integer >= 1, got {log_freq!r}.")
        self.log_freq = int(log_freq)
        self._last_logged_update = 0
        self._last_logged_timesteps = 0

    def _on_training_start(self) -> None:
        self._last_logged_update = self.model._n_updates
        self._last_logged_timesteps = self.num_timesteps
        self._tensorboard = next(
            (fmt for fmt in self.logger.output_formats if isinstance(fmt, TensorBoardOutputFormat)), None
        )
        if hasattr(self.model, "controller_trace"):
            self.model.controller_trace = []  # MADDPG and DOP append (n_updates, values) at every controller step

    def _on_step(self) -> bool:
        self._maybe_log()
        return True

    def _on_rollout_start(self) -> None:
        # Gradient steps run between rollouts: log them before the next rollout's first env step.
        self._maybe_log()

    def _on_training_end(self) -> None:
        self._maybe_log()
        if hasattr(self.model, "controller_trace"):
            self.model.controller_trace = None  # recording stops with the logger

    def _maybe_log(self) -> None:
        trace = getattr(self.model, "controller_trace", None)
        if trace is None:
            n_updates = self.model._n_updates
            if n_updates // self.log_freq <= self._last_logged_update // self.log_freq:
                return
            entries = [(n_updates, self.values())]
        else:
            if not trace:
                return
            entries, trace[:] = list(trace), []
        # The gradient steps of one train() call spread evenly over the env steps collected since the last one.
        start, stop = self._last_logged_timesteps, self.num_timesteps
        logged = False
        for k, (n_updates, values) in enumerate(entries):
            if n_updates // self.log_freq <= self._last_logged_update // self.log_freq:
                continue
            self._last_logged_update = n_updates
            logged = True
            step = stop if len(entries) == 1 else start + round((k + 1) * (stop - start) / len(entries))
            for key, value in values.items():
                if not np.isfinite(value):
                    continue
                self.logger.record(key, value, exclude=excluded_formats(key, "tensorboard"))
                if self._tensorboard is not None:
                    self._tensorboard.writer.add_scalar(key, value, step)
        self._last_logged_timesteps = stop
        if logged and self._tensorboard is not None:
            self._tensorboard.writer.flush()

    def values(self) -> dict[str, float]:
        """The scalars to log now, by key."""
        controller = getattr(self.model, "lr_controller", None)
        if controller is None:
            return self._sb3_rates()
        return controller_values(controller, self.model.policy.agent_layout["agents"])

    def _sb3_rates(self) -> dict[str, float]:
        out = {}
        for name in ("actor", "critic", "policy"):
            optimizer = getattr(getattr(self.model, name, None), "optimizer", None)
            if optimizer is not None:
                out[f"lr/{name}"] = float(optimizer.param_groups[0]["lr"])
        optimizer = getattr(self.model, "ent_coef_optimizer", None)
        if optimizer is not None:
            out["lr/ent_coef"] = float(optimizer.param_groups[0]["lr"])
        return out


def controller_values(controller: Any, agents: list[str]) -> dict[str, float]:
    """A controller's rates and contributions now, by :class:`LearningRateLogger`'s keys."""
    actor_lrs = np.asarray(controller.actor_lrs, dtype=float)
    norm = float(np.linalg.norm(actor_lrs))
    out = {"lr/critic": float(controller.critic_lr), "lr/actor_norm": norm}
    for agent, lr in zip(agents, actor_lrs):
        out[f"lr/actor/{agent}"] = float(lr)
        out[f"lr/actor_direction/{agent}"] = float(lr / norm) if norm > 0 else 0.0
    if controller.critic_contribution is not None:
        out["adama/critic_contribution"] = float(controller.critic_contribution)
    if controller.actor_contributions is not None:
        for agent, d in zip(agents, np.asarray(controller.actor_contributions, dtype=float)):
            out[f"adama/actor_contribution/{agent}"] = float(d)
    m = getattr(controller, "m", None)
    if isinstance(m, (int, float)):
        out["adama/m"] = float(m)
    share = getattr(controller, "critic_share", None)
    if isinstance(share, float):
        out["adama/critic_share"] = share  # the target of l_c / l before clipping (AdaMa's balance)
    return out
