"""
The methods the paper compares (Jiang & Lu, AAMAS 2023, Section 4.1 and Figures 3, 7, 9), and two that
practitioners would pick instead, as changes to a config entry's controller and optimizer.

Every method starts from the settings the entry holds for one controller alias (``lr_controller_kwargs[alias]``,
Table 1 or 2) and changes only what defines it. As Section 4.1 says, "except AdaGrad, all other methods use SGD
optimizer without momentum" (RMSprop, Figure 9, is its own optimizer too); the two practitioner's methods use Adam.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import torch as th

from sb3_adama.experiments.config import controller_settings


@dataclasses.dataclass(frozen=True)
class Method:
    """
    One method of a comparison.

    :param name: its id on the command line and in file names
    :param label: its name in figures (the paper's)
    :param alias: the controller alias it runs, whose settings it takes from the config entry
    :param overrides: controller arguments that define the method, on top of those settings
    :param optimizer: the ``torch.optim`` class name of every network's optimizer
    :param rate: if set, fixed rates ``l_c = l_a_i = rate`` for every actor instead of the entry's rates
    :param description: what it is, in a sentence
    """

    name: str
    label: str
    alias: str
    overrides: dict[str, Any]
    optimizer: str
    rate: float | None = None
    description: str = ""

    def model_kwargs(self, model_kwargs: dict[str, Any], n_agents: int) -> dict[str, Any]:
        """
        :param model_kwargs: a config entry's constructor arguments (:func:`sb3_adama.experiments.config.split_entry`)
        :param n_agents: the env's number of agents (for ``rate``: ``||l_a|| = rate sqrt(N)``)
        :return: a copy with this method's ``lr_controller``, ``lr_controller_kwargs`` and optimizer
        """
        settings = controller_settings(model_kwargs, self.alias)
        if self.rate is not None:
            settings = dict(critic_lr=self.rate, actor_lr_norm=self.rate * math.sqrt(n_agents))
        out = dict(model_kwargs)
        out["lr_controller"] = self.alias
        out["lr_controller_kwargs"] = {**settings, **self.overrides}
        policy_kwargs = dict(out.get("policy_kwargs") or {})
        optimizer_class = getattr(th.optim, self.optimizer)
        if policy_kwargs.get("optimizer_class", th.optim.Adam) is not optimizer_class:
            # The entry's optimizer arguments belong to its optimizer (e.g. SGD's momentum), not to this one.
            policy_kwargs.pop("optimizer_kwargs", None)
        policy_kwargs["optimizer_class"] = optimizer_class
        out["policy_kwargs"] = policy_kwargs
        return out


METHODS: dict[str, Method] = {
    method.name: method
    for method in (
        Method(
            "adama",
            "AdaMa",
            "adama",
            {"order": 1, "actor_floor": 0.0},
            "SGD",
            description="eq. (2) for l_c and ||l_a||, then eq. (1) for the direction of l_a; SGD.",
        ),
        Method(
            "adama_2nd",
            "AdaMa (2nd order)",
            "adama",
            {"order": 2, "actor_floor": 0.0},
            "SGD",
            description="AdaMa with eq. (3), the second-order actor contributions; SGD. With a ReLU critic "
            "(the paper's) its Hessian term is zero and it equals AdaMa.",
        ),
        Method(
            "adama_lookahead",
            "AdaMa (lookahead)",
            "adama",
            {"order": "lookahead", "actor_floor": 0.0},
            "SGD",
            description="AdaMa whose actor contributions differentiate the critic at the actors' linearised "
            "next actions (beyond the paper); SGD.",
        ),
        Method(
            "fixed",
            "Fixed lr",
            "fixed",
            {},
            "SGD",
            description="the grid-searched l_c and ||l_a|| of the entry, each actor at ||l_a|| / sqrt(N); SGD.",
        ),
        Method(
            "adaptive_direction",
            "Adaptive l_a direction",
            "adaptive_direction",
            {"order": 1, "actor_floor": 0.0},
            "SGD",
            description="Fixed lr's l_c and ||l_a||, the direction of l_a by eq. (1); SGD.",
        ),
        Method(
            "adaptive_direction_2nd",
            "Adaptive l_a direction (2nd)",
            "adaptive_direction",
            {"order": 2, "actor_floor": 0.0},
            "SGD",
            description="Fixed lr's l_c and ||l_a||, the direction of l_a by eq. (3); SGD.",
        ),
        Method(
            "adaptive_direction_lookahead",
            "Adaptive l_a direction (lookahead)",
            "adaptive_direction",
            {"order": "lookahead", "actor_floor": 0.0},
            "SGD",
            description="Fixed lr's l_c and ||l_a||, the direction of l_a from lookahead contributions; SGD.",
        ),
        Method(
            "adaptive_magnitude",
            "Adaptive l_c and ||l_a||",
            "adaptive_magnitude",
            {},
            "SGD",
            description="l_c and ||l_a|| by eq. (2), each actor at ||l_a|| / sqrt(N); SGD.",
        ),
        Method(
            "adagrad",
            "AdaGrad",
            "fixed",
            {},
            "Adagrad",
            description="torch's Adagrad from Fixed lr's rates (its initial rates, Section 4.1).",
        ),
        Method(
            "rmsprop",
            "RMSprop",
            "fixed",
            {},
            "RMSprop",
            description="torch's RMSprop (no momentum) at the entry's fixed rates (Figure 9).",
        ),
        Method(
            "sgd",
            "SGD",
            "fixed",
            {},
            "SGD",
            description="SGD at the entry's fixed rates: Fixed lr under the name of Figure 9.",
        ),
        Method(
            "adam",
            "Adam (0.01)",
            "fixed",
            {},
            "Adam",
            rate=0.01,
            description="Adam at l_c = l_a_i = 0.01 for every network, what practitioners use (BenchMARL).",
        ),
        Method(
            "adam_fixed",
            "Adam (fixed rates)",
            "fixed",
            {},
            "Adam",
            description="Adam at the entry's fixed l_c and ||l_a||, each actor at ||l_a|| / sqrt(N): with a grid "
            "search's pair, the tuned Adam a practitioner with compute would run.",
        ),
        Method(
            "adama_adam",
            "AdaMa on Adam",
            "adama",
            {"l": 2e-2, "m": "auto", "actor_floor": 0.0},
            "Adam",
            description="Adam whose rates AdaMa sets from optimizer-aware contributions (l = 0.02, m chosen from "
            "the first 100 updates), eq. (1) without a floor: MADDPG's default before its actor_floor, the runs the "
            "study calls the default.",
        ),
        Method(
            "adama_adam_floor",
            "AdaMa on Adam (actor floor 0.5)",
            "adama",
            {"l": 2e-2, "m": "auto", "actor_floor": 0.5},
            "Adam",
            description="adama_adam with every actor's share of ||l_a|| at least 0.5 / sqrt(N): MADDPG's and DOP's "
            "default controller.",
        ),
    )
}

# AdaMa with the balances without m (beyond the paper; AdaMa's ``balance``), on SGD at the entry's l and on Adam at
# MADDPG's default l = 0.02: the candidates screened for a balance that needs no m.
_BALANCE_LABELS = {"tracking": "tracking m", "relative": "relative", "rank": "rank", "share": "share"}
for _balance, _label in _BALANCE_LABELS.items():
    METHODS[f"adama_{_balance}"] = Method(
        f"adama_{_balance}",
        f"AdaMa ({_label})",
        "adama",
        {"order": 1, "balance": _balance, "m": None, "actor_floor": 0.0},
        "SGD",
        description=f"AdaMa with balance={_balance!r} instead of eq. (2)'s m, then eq. (1); SGD.",
    )
    METHODS[f"adama_adam_{_balance}"] = Method(
        f"adama_adam_{_balance}",
        f"AdaMa on Adam ({_label})",
        "adama",
        {"l": 2e-2, "balance": _balance, "m": None, "actor_floor": 0.0},
        "Adam",
        description=f"AdaMa on Adam (l = 0.02) with balance={_balance!r} instead of eq. (2)'s m.",
    )

# The methods of the paper's figures.
FIGURE_3 = ("adama", "fixed", "adaptive_direction", "adaptive_magnitude", "adagrad")
FIGURE_7 = ("adaptive_direction", "adaptive_direction_2nd")
FIGURE_9 = ("adama", "sgd", "rmsprop")


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"Unknown method {name!r}: use one of {sorted(METHODS)}.") from None


def parse_methods(text: str) -> list[Method]:
    """``"adama,fixed"`` -> the two methods, in that order, each once."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise ValueError(f"No method in {text!r}: give a comma-separated list such as adama,fixed.")
    return [get_method(name) for name in dict.fromkeys(names)]
