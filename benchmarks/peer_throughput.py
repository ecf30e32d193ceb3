"""Training throughput on the peer task (mpe2 simple spread) against mpe2's own stepping, in one run.

    python benchmarks/peer_throughput.py                 # 20k env steps per round, 3 rounds
    python benchmarks/peer_throughput.py --quick         # 5k, 1 round
    python benchmarks/peer_throughput.py --docs docs/BENCHMARKS.md   # and write the table there

The task is BenchMARL's MADDPG task: mpe2's simple spread (``simple_spread_v4``, or ``_v3`` on mpe2 1.1) with N = 3
agents, 25-step episodes, continuous actions, trained through ``JointActionWrapper`` with batch 1024 and one gradient
step per finished episode, MADDPG's defaults otherwise (Adam steered by AdaMa). Measured, interleaved in rounds so
that they share the machine's load alike:

- mpe2's raw stepping: ``parallel_env.step`` with random actions (their drawing not timed), resets included;
- ``MADDPG.learn``, its wall time split into the inner env's own ``step``/``reset`` (timed inside the wrapper), the
  gradient steps (``train``), and the rest: acting, the wrapper's and SB3's conversions, the replay buffer, logging;
- the same with acting through the loop over the actors (``act`` forced to the module loop) instead of the
  batched forward.

Each row's rate is its best round. The "other" column is what the package adds per env step beyond the env's work
and the gradient steps; the ratio to mpe2's raw rate bounds what can be gained (the gradient steps stay).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sb3_adama import MADDPG  # noqa: E402
from sb3_adama.envs import JointActionWrapper  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_section import write_benchmark  # noqa: E402

SECTION = "## Peer-task throughput"
SPREAD = "mpe2.simple_spread_v4" if importlib.util.find_spec("mpe2.simple_spread_v4") else "mpe2.simple_spread_v3"
ENV_KWARGS = dict(N=3, max_cycles=25, continuous_actions=True)


class TimedEnv:
    """The inner PettingZoo env, with the seconds spent in its own ``step`` and ``reset`` added up."""

    def __init__(self, env) -> None:
        self.env = env
        self.seconds = 0.0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, actions):
        start = time.perf_counter()
        out = self.env.step(actions)
        self.seconds += time.perf_counter() - start
        return out

    def reset(self, *args, **kwargs):
        start = time.perf_counter()
        out = self.env.reset(*args, **kwargs)
        self.seconds += time.perf_counter() - start
        return out


class TimedMADDPG(MADDPG):
    """MADDPG that adds up the wall time of its gradient steps (and can act through the loop over the actors)."""

    train_seconds = 0.0
    loop_actors = False

    def train(self, gradient_steps: int, batch_size: int = 1024) -> None:
        start = time.perf_counter()
        super().train(gradient_steps, batch_size)
        self.train_seconds += time.perf_counter() - start

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.loop_actors:
            self.policy.__dict__["_batched_actors"] = False  # act() then runs the module loop


def raw_rate(steps: int, seed: int) -> float:
    """Env steps per second of mpe2's parallel env with random actions drawn beforehand."""
    env = importlib.import_module(SPREAD).parallel_env(**ENV_KWARGS)
    rng = np.random.default_rng(seed)
    pool = [{agent: rng.uniform(0, 1, 5).astype(np.float32) for agent in env.possible_agents} for _ in range(512)]
    env.reset(seed=seed)
    start = time.perf_counter()
    for t in range(steps):
        _, _, terminations, truncations, _ = env.step(pool[t % len(pool)])
        if any(terminations.values()) or any(truncations.values()):
            env.reset()
    return steps / (time.perf_counter() - start)


def train_rate(steps: int, seed: int, loop_actors: bool) -> tuple[float, float, float]:
    """Env steps per second of MADDPG.learn, and the fractions of its wall time in the env and in gradient steps."""
    inner = TimedEnv(importlib.import_module(SPREAD).parallel_env(**ENV_KWARGS))
    env = JointActionWrapper(inner)
    model_class = type("Timed", (TimedMADDPG,), {"loop_actors": loop_actors})
    model = model_class("MlpPolicy", env, seed=seed, batch_size=1024, learning_starts=1024, device="cpu")
    start = time.perf_counter()
    model.learn(steps)
    wall = time.perf_counter() - start
    return model.num_timesteps / wall, inner.seconds / wall, model.train_seconds / wall


def measure(args: argparse.Namespace) -> list[tuple[str, float, float | None, float | None]]:
    best: dict[str, tuple[float, float | None, float | None]] = {}
    for round_ in range(args.rounds):
        rows = {"mpe2 raw stepping": (raw_rate(args.steps, round_), None, None)}
        rows["MADDPG.learn (batched acting)"] = train_rate(args.steps, round_, loop_actors=False)
        rows["MADDPG.learn (acting: loop over actors)"] = train_rate(args.steps, round_, loop_actors=True)
        for name, row in rows.items():
            if name not in best or row[0] > best[name][0]:
                best[name] = row
        if not args.quiet:
            print(f"round {round_ + 1}/{args.rounds} done", file=sys.stderr)
    return [(name, *row) for name, row in best.items()]


def table(rows: list[tuple[str, float, float | None, float | None]]) -> str:
    raw = rows[0][1]
    lines = [
        "| what | env steps/s | × mpe2 raw | env | gradient steps | other |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, rate, env_share, train_share in rows:
        if env_share is None:
            lines.append(f"| {name} | {rate:,.0f} | 1.00 | 100% | – | – |")
            continue
        other = 1 - env_share - train_share
        lines.append(
            f"| {name} | {rate:,.0f} | {rate / raw:.2f} | {env_share:.0%} | {train_share:.0%} | {other:.0%} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds; each row keeps its best")
    parser.add_argument("--quick", action="store_true", help="5k env steps, one round")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--docs", type=Path, help="also write the table under this heading of a Markdown file")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.rounds = 5_000, 1
    th.set_num_threads(args.threads)
    rows = measure(args)
    result = table(rows)
    print(result)
    if args.docs is not None:
        command = "python benchmarks/peer_throughput.py" + (" --quick" if args.quick else "")
        machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {th.__version__}"
        description = (
            f"MADDPG on mpe2's `{SPREAD.split('.')[1]}` (N = 3, 25-step episodes, continuous actions, batch 1024, one "
            "gradient step per episode) against mpe2's own stepping in the same run; the shares split "
            f"`learn()`'s wall time. Best of {args.rounds} interleaved rounds of {args.steps:,} env steps."
        )
        write_benchmark(args.docs, SECTION, description, command, result, machine)


if __name__ == "__main__":
    main()
