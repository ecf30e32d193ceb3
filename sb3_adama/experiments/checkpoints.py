"""
Checkpoints of a run, so that an interrupted run continues exactly where its last checkpoint left it.

A checkpoint is a folder ``<run>/checkpoint/`` holding everything training reads from: the model (networks,
targets, optimizers, the controller's state, the exploration schedule, every random generator: ``model.zip``), the
filled part of the replay buffer (``buffer.npz``), the training env's state (``env.pkl``), and the run's own
record (the evaluations so far, the episode count; ``state.json``, written last, with a checksum of every file).

The env's state: the package's MPE vector env is plain numpy and is pickled whole. Any other env is made
replayable (:class:`ReplayableEnv`): each copy starts every episode from a seed it draws from its own generator,
and records the actions of the current episode; restoring resets a new copy with that seed and steps through those
actions, which puts a deterministic env (MuJoCo, mpe2) in the same state bit for bit.

Writing is atomic: a new checkpoint is written to ``checkpoint.tmp/`` and only then replaces ``checkpoint/``, whose
previous content becomes ``checkpoint.prev/``; at most these two are kept. Reading checks the format version, the
run's settings and the checksums, and falls back from the newest to the previous checkpoint, then to none.

A checkpoint is as large as its replay buffer (over 100 MB per 50,000 MuJoCo steps), too large to move to another
machine or keep in a repository. :func:`write_portable` makes a **portable** copy, ``checkpoint.portable/``, that
holds the model, the env's state and only the buffer's actions (tens of bytes a step): the run's env, seeded as the
run seeded it, steps through those actions again and rebuilds every transition of the buffer
(:func:`replay_buffer`), bit for bit on the same machine (each array is checked against a checksum taken when the
copy was made). On another machine the env's arithmetic may round otherwise; a difference is then reported, and the
run goes on from the transitions as replayed there. Only a buffer that has not wrapped can be replayed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import shutil
from typing import Any

import cloudpickle
import gymnasium as gym
import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_adama.common.lr_controllers import settings_by_alias
from sb3_adama.version import __version__

# Bumped whenever what a checkpoint holds, or how, changes: older checkpoints are then refused (the run starts again).
CHECKPOINT_FORMAT = 1
# A portable checkpoint (its buffer replayed from its actions) has its own format number: older versions refuse it.
PORTABLE_FORMAT = 2
NAMES = ("checkpoint", "checkpoint.prev", "checkpoint.portable")


class ReplayableEnv(gym.Wrapper):
    """
    An env whose state can be saved as ``(episode seed, actions so far)`` and restored by replaying them.

    ``reset(seed=s)`` re-seeds the wrapper's generator with ``s``; every reset (``seed`` or not, e.g. a vector env's
    automatic one) then resets the env with a fresh seed drawn from that generator, so each episode's start is a
    function of the generator's state.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._seeds = np.random.default_rng()
        self._episode_seed: int | None = None
        self._actions: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        self._episode_seed = int(self._seeds.integers(2**31 - 1))
        self._actions = []
        return self.env.reset(seed=self._episode_seed, options=options)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        self._actions.append(np.array(action, copy=True))
        return self.env.step(action)

    def replay_state(self) -> dict[str, Any]:
        """The state to restore this copy from (small: one episode's actions)."""
        return {
            "generator": self._seeds.bit_generator.state,
            "episode_seed": self._episode_seed,
            "actions": [action.copy() for action in self._actions],
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Put this (new) copy in the saved state: reset with the episode's seed, replay the episode's actions."""
        self._seeds = np.random.default_rng()
        self._seeds.bit_generator.state = state["generator"]
        self._episode_seed = state["episode_seed"]
        self._actions = []
        if self._episode_seed is None:
            return
        self.env.reset(seed=self._episode_seed)
        for action in state["actions"]:
            self.step(action)


def replayable(vec_env: VecEnv) -> bool:
    """Whether every copy of a ``DummyVecEnv`` is a :class:`ReplayableEnv` (the runner's non-MPE training envs)."""
    return isinstance(vec_env, DummyVecEnv) and all(isinstance(env, ReplayableEnv) for env in vec_env.envs)


def env_state(vec_env: VecEnv) -> Any:
    if replayable(vec_env):
        return {"replay": [env.replay_state() for env in vec_env.envs]}
    # The package's MPE vector env (plain numpy): pickled whole.
    return {"pickled": cloudpickle.dumps(vec_env)}


def restore_env(vec_env: VecEnv, state: Any) -> VecEnv:
    """The training env in the saved state: ``vec_env`` (a new one) restored in place, or the unpickled env."""
    if "replay" in state:
        if not replayable(vec_env) or len(vec_env.envs) != len(state["replay"]):
            raise ValueError("the checkpoint's env copies do not match the run's env")
        for env, copy_state in zip(vec_env.envs, state["replay"], strict=True):
            env.restore(copy_state)
        return vec_env
    vec_env.close()
    return cloudpickle.loads(state["pickled"])


def _buffer_arrays(buffer: ReplayBuffer) -> dict[str, np.ndarray]:
    """The buffer's per-transition arrays (first axis: ``buffer_size``), whole."""
    return {
        name: value
        for name, value in vars(buffer).items()
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == buffer.buffer_size
    }


def save_buffer(buffer: ReplayBuffer, path: pathlib.Path) -> None:
    """The filled part of the replay buffer: a checkpoint grows with the transitions stored, not the capacity."""
    filled = buffer.buffer_size if buffer.full else buffer.pos
    meta = np.array(json.dumps({"pos": int(buffer.pos), "full": bool(buffer.full), "size": buffer.buffer_size}))
    with path.open("wb") as file:
        np.savez(file, __meta__=meta, **{name: value[:filled] for name, value in _buffer_arrays(buffer).items()})


def load_buffer(buffer: ReplayBuffer, path: pathlib.Path) -> None:
    with np.load(path, allow_pickle=False) as saved:
        meta = json.loads(str(saved["__meta__"]))
        if meta["size"] != buffer.buffer_size:
            raise ValueError(
                f"the checkpoint's replay buffer holds {meta['size']} transitions, the run's {buffer.buffer_size}"
            )
        for name, target in _buffer_arrays(buffer).items():
            values = saved[name]
            if values.shape[1:] != target.shape[1:] or values.dtype != target.dtype:
                raise ValueError(f"the checkpoint's replay buffer array {name!r} has another shape or type")
            target[: len(values)] = values
    buffer.pos, buffer.full = meta["pos"], meta["full"]


def _sha256(path: pathlib.Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclasses.dataclass
class Checkpoint:
    """A checkpoint found on disk and checked: its folder and its ``state.json``."""

    path: pathlib.Path
    state: dict[str, Any]

    @property
    def num_timesteps(self) -> int:
        return int(self.state["num_timesteps"])

    @property
    def portable(self) -> bool:
        """Whether its replay buffer is to be replayed from its actions (:func:`write_portable`)."""
        return self.state.get("format") == PORTABLE_FORMAT


def write_checkpoint(run_dir: pathlib.Path, model: Any, env: VecEnv, record: dict[str, Any], settings: Any) -> None:
    """
    Write a checkpoint of ``model`` (with its replay buffer) and ``env`` in ``run_dir``, atomically; keep the
    previous one as ``checkpoint.prev``.

    :param record: the run's own state to restore with it (JSON values)
    :param settings: the run's settings (a checkpoint of other settings is refused when read)
    """
    tmp = run_dir / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    save_buffer(model.replay_buffer, tmp / "buffer.npz")
    with (tmp / "env.pkl").open("wb") as file:
        cloudpickle.dump(env_state(env), file)
    files = {name: _sha256(tmp / name) for name in ("model.zip", "buffer.npz", "env.pkl")}
    state = {
        "format": CHECKPOINT_FORMAT,
        "sb3_adama": __version__,
        "num_timesteps": int(model.num_timesteps),
        "settings": settings,
        "record": record,
        "files": files,
    }
    # state.json last: a folder without it (or with a wrong checksum) is never taken for a checkpoint.
    (tmp / "state.json").write_text(json.dumps(state))
    current, previous = run_dir / NAMES[0], run_dir / NAMES[1]
    if current.exists():
        shutil.rmtree(previous, ignore_errors=True)
        current.rename(previous)
    tmp.rename(current)


def with_actor_floor(settings: Any, missing: float) -> Any:
    """
    A run's settings with AdaMa's ``actor_floor`` written out where its ``lr_controller_kwargs`` leave it to the
    default, as ``missing``: the current default for the settings of a run to train (so that what defines it is
    recorded), 0 for settings recorded without one (they were recorded while eq. (1) as written was the default).
    A controller whose direction does not adapt has no floor: 0 either way. Other settings are returned as they are.
    """
    model = settings.get("model_kwargs") if isinstance(settings, dict) else None
    alias = model.get("lr_controller", "adama") if isinstance(model, dict) else None
    if not isinstance(alias, str) or alias.lower() not in ("adama", "adaptive_direction", "adaptive_magnitude"):
        return settings
    alias = alias.lower()
    kwargs = model.get("lr_controller_kwargs") or {}
    by_alias = settings_by_alias(kwargs) if isinstance(kwargs, dict) else None
    own = by_alias.get(alias) if by_alias is not None else kwargs
    if not isinstance(own, dict) or "actor_floor" in own:
        return settings
    no_direction = alias == "adaptive_magnitude" or own.get("adapt_direction") is False
    own = {**own, "actor_floor": 0.0 if no_direction else missing}
    kwargs = {**kwargs, alias: own} if by_alias is not None else own
    return {**settings, "model_kwargs": {**model, "lr_controller_kwargs": kwargs}}


def differing_keys(stored: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """The keys of two run settings whose values differ, one missing from either side included, sorted."""
    return sorted(key for key in set(stored) | set(current) if stored.get(key) != current.get(key))


def check_checkpoint(path: pathlib.Path, settings: Any = None, check_settings: bool = True) -> Checkpoint:
    """
    :return: the checkpoint in ``path`` if it is complete, of this format and these settings (unless not
        ``check_settings``)
    :raises ValueError: why it cannot be used
    """
    state_file = path / "state.json"
    if not state_file.is_file():
        raise ValueError("it is incomplete (no state.json: it was being written when the run stopped)")
    try:
        state = json.loads(state_file.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"its state.json is unreadable ({error})") from None
    if state.get("format") not in (CHECKPOINT_FORMAT, PORTABLE_FORMAT):
        raise ValueError(
            f"it has checkpoint format {state.get('format')!r} (sb3-adama {state.get('sb3_adama')}), this version "
            f"of sb3-adama reads formats {CHECKPOINT_FORMAT} and {PORTABLE_FORMAT}"
        )
    recorded = with_actor_floor(state.get("settings"), 0.0)
    if check_settings and recorded != settings:
        keys = differing_keys(recorded or {}, settings or {})
        raise ValueError(f"it was written with other settings ({', '.join(keys)})")
    needed = ("model.zip", "env.pkl", "actions.npz" if state["format"] == PORTABLE_FORMAT else "buffer.npz")
    files = state.get("files", {})
    if any(name not in files for name in needed) or (state["format"] == PORTABLE_FORMAT and "buffer" not in state):
        raise ValueError(f"its state.json does not describe a format {state['format']} checkpoint")
    for name, digest in files.items():
        if not (path / name).is_file() or _sha256(path / name) != digest:
            raise ValueError(f"its {name} is missing or corrupt (checksum mismatch)")
    return Checkpoint(path, state)


def find_checkpoint(run_dir: pathlib.Path, settings: Any) -> tuple[Checkpoint | None, list[str]]:
    """
    The newest usable checkpoint of a run, and why each newer one was passed over.

    :return: the checkpoint (or None) and one line per checkpoint that could not be used
    """
    shutil.rmtree(run_dir / "checkpoint.tmp", ignore_errors=True)
    reasons = []
    for name in NAMES:
        path = run_dir / name
        if not path.exists():
            continue
        try:
            return check_checkpoint(path, settings), reasons
        except ValueError as error:
            reasons.append(f"{name}/ cannot be used: {error}")
    return None, reasons


def _digests(arrays: dict[str, np.ndarray]) -> dict[str, str]:
    """A checksum of each array's values (its bytes, C order)."""
    return {name: hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest() for name, value in arrays.items()}


def write_portable(run_dir: pathlib.Path) -> pathlib.Path:
    """
    Write ``run_dir/checkpoint.portable/`` from the run's newest complete checkpoint: its model, env state and
    record, with the replay buffer's actions in place of the buffer and a checksum of each of the buffer's arrays.

    :return: the portable checkpoint's folder
    :raises ValueError: no complete checkpoint, an env that is not replayable, or a buffer that has wrapped
    """
    checkpoint, reasons = None, []
    for name in NAMES[:2]:
        if (run_dir / name).exists():
            try:
                checkpoint = check_checkpoint(run_dir / name, check_settings=False)
                break
            except ValueError as error:
                reasons.append(f"{name}/: {error}")
    if checkpoint is None:
        raise ValueError(
            f"{run_dir} has no complete checkpoint to make portable" + (f" ({'; '.join(reasons)})" if reasons else "")
        )
    target = run_dir / NAMES[2]
    tmp = run_dir / "checkpoint.portable.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        # Copied first, then checked against the checkpoint's own checksums: a training process may replace the
        # checkpoint meanwhile (checkpoint/ becoming checkpoint.prev/), and the copy must be of one checkpoint.
        for name in ("model.zip", "env.pkl", "buffer.npz"):
            shutil.copy2(checkpoint.path / name, tmp / name)
            if _sha256(tmp / name) != checkpoint.state["files"][name]:
                raise ValueError(f"{run_dir}: its checkpoint changed while it was read: run the command again")
        if "replay" not in _read_pickle(tmp / "env.pkl"):
            raise ValueError(
                f"{run_dir}: its env is pickled whole, not replayable: its checkpoint cannot be made portable"
            )
        with np.load(tmp / "buffer.npz", allow_pickle=False) as saved:
            meta = json.loads(str(saved["__meta__"]))
            if meta["full"]:
                raise ValueError(
                    f"{run_dir}: its replay buffer has wrapped (its first transitions are gone), so it cannot be "
                    "replayed from the start: the checkpoint cannot be made portable"
                )
            arrays = {name: saved[name] for name in saved.files if name != "__meta__"}
    except Exception:
        shutil.rmtree(tmp, ignore_errors=True)
        # An older portable copy would carry the run on from an older step without a word: it goes too.
        shutil.rmtree(target, ignore_errors=True)
        raise
    (tmp / "buffer.npz").unlink()
    with (tmp / "actions.npz").open("wb") as file:
        np.savez_compressed(file, actions=arrays["actions"])
    state = dict(checkpoint.state, format=PORTABLE_FORMAT, sb3_adama=__version__)
    state["files"] = {name: _sha256(tmp / name) for name in ("model.zip", "env.pkl", "actions.npz")}
    state["buffer"] = {"pos": int(meta["pos"]), "size": int(meta["size"]), "arrays": _digests(arrays)}
    (tmp / "state.json").write_text(json.dumps(state))
    shutil.rmtree(target, ignore_errors=True)
    tmp.rename(target)
    return target


def replay_buffer(model: Any, env: VecEnv, checkpoint: Checkpoint, seed: int) -> list[str]:
    """
    Rebuild ``model``'s replay buffer from a portable checkpoint's actions by stepping ``env``, a new env of the
    run made and seeded as the run made and seeded its own, which ends in the state the checkpoint's env was in.
    The transitions are stored as training stored them (SB3's ``_store_transition``: the final observation of an
    episode, truncations bootstrapped); the model's counters are left as they were saved.

    :return: the buffer's arrays that differ from the recorded ones (empty when the replay is exact)
    """
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    with np.load(checkpoint.path / "actions.npz", allow_pickle=False) as saved:
        actions = saved["actions"]
    buffer = model.replay_buffer
    expected = checkpoint.state["buffer"]
    if expected["size"] != buffer.buffer_size:
        raise ValueError(
            f"the checkpoint's replay buffer holds {expected['size']} transitions, the run's {buffer.buffer_size}"
        )
    # An env (or wrapper) that draws from numpy's or torch's global generators would move them: they are put back
    # as the checkpoint left them (the model's own are in its random state too).
    random_state = model._get_random_state() if hasattr(model, "_get_random_state") else None
    env.seed(seed)
    model._last_obs = env.reset()
    model._last_original_obs = model._last_obs
    for buffer_action in actions:
        new_obs, rewards, dones, infos = env.step(model.policy.unscale_action(buffer_action))
        OffPolicyAlgorithm._store_transition(model, buffer, buffer_action, new_obs, rewards, dones, infos)
    if random_state is not None:
        model._set_random_state(random_state)
    if buffer.pos != expected["pos"] or buffer.full:
        raise ValueError(f"the replay stored {buffer.pos} transitions, the checkpoint's buffer {expected['pos']}")
    digests = _digests({name: value[: buffer.pos] for name, value in _buffer_arrays(buffer).items()})
    differ = sorted(name for name, digest in expected["arrays"].items() if digests.get(name) != digest)
    recorded = _read_pickle(checkpoint.path / "env.pkl")["replay"]
    if not _same_replay_states(env_state(env)["replay"], recorded):
        differ.append("the env's state")
    return differ


def _same_replay_states(first: list[dict[str, Any]], second: list[dict[str, Any]]) -> bool:
    """Whether two lists of :meth:`ReplayableEnv.replay_state` are the same (seeds, generators, actions)."""
    if len(first) != len(second):
        return False
    for a, b in zip(first, second):
        if a["generator"] != b["generator"] or a["episode_seed"] != b["episode_seed"]:
            return False
        if len(a["actions"]) != len(b["actions"]):
            return False
        if not all(np.array_equal(x, y) for x, y in zip(a["actions"], b["actions"])):
            return False
    return True


def _read_pickle(path: pathlib.Path) -> Any:
    with path.open("rb") as file:
        return cloudpickle.load(file)


def remove_checkpoints(run_dir: pathlib.Path) -> None:
    for name in (*NAMES, "checkpoint.tmp", "checkpoint.portable.tmp"):
        shutil.rmtree(run_dir / name, ignore_errors=True)
