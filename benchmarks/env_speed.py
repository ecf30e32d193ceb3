"""Steps per second of the MPE scenarios' two faces, as ratios to mpe2's simple_spread measured in the same run.

The reference is mpe2's ``simple_spread_v4.parallel_env(N=4, continuous_actions=True)`` (``simple_spread_v3`` on
mpe2 1.1, whichever is installed). Every env is stepped with
random actions drawn beforehand (so that sampling is not timed for any of them) and reset whenever its episode
ends (so resets are timed for all of them). A vector env's rate counts each copy's step. Each rate is the best of
``--repeats`` rounds, the rounds interleaving all envs so that they share the machine's load alike.

    python benchmarks/env_speed.py                       # print the table
    python benchmarks/env_speed.py --docs docs/BENCHMARKS.md   # and write it under "## Environment speed"
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

# Runs from a checkout without installing the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sb3_adama.envs.mpe import SCENARIOS, make_vec_env  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_section import write_benchmark  # noqa: E402

SECTION = "## Environment speed"
# mpe2 1.2 renamed simple_spread_v3 (mpe2 1.1) to simple_spread_v4: the same task.
SPREAD = "mpe2.simple_spread_v4" if importlib.util.find_spec("mpe2.simple_spread_v4") else "mpe2.simple_spread_v3"
TARGETS = {"PettingZoo": 10.0, "VecEnv": 200.0}  # issue 4: the faces' required ratios to mpe2


def parallel_stepper(env, rng: np.random.Generator, low: float, pool: int = 512) -> Callable[[int], int]:
    """Return ``run(n)`` that steps a PettingZoo parallel env ``n`` times (resetting it as needed)."""
    env.reset(seed=0)
    actions = [
        {agent: rng.uniform(low, 1.0, env.action_space(agent).shape).astype(np.float32) for agent in env.agents}
        for _ in range(pool)
    ]

    def run(n: int) -> int:
        for k in range(n):
            env.step(actions[k % pool])
            if not env.agents:
                env.reset()
        return n

    return run


def vec_stepper(vec_env, rng: np.random.Generator, pool: int = 64) -> Callable[[int], int]:
    """Return ``run(n)`` that steps an SB3 VecEnv ``n`` times; it returns the number of copy-steps."""
    vec_env.reset()
    actions = rng.uniform(-1.0, 1.0, (pool, vec_env.num_envs, vec_env.action_space.shape[0])).astype(np.float32)

    def run(n: int) -> int:
        for k in range(n):
            vec_env.step(actions[k % pool])
        return n * vec_env.num_envs

    return run


def rate(run: Callable[[int], int], seconds: float) -> float:
    """Steps per second of ``run`` over about ``seconds`` of wall time (after a short warm-up)."""
    run(20)
    steps, batch, start = 0, 10, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        steps += run(batch)
        batch = min(batch * 2, 1000)
    return steps / elapsed


def measure(args: argparse.Namespace) -> tuple[float, list[tuple[str, str, int, float]]]:
    simple_spread = importlib.import_module(SPREAD)
    rng = np.random.default_rng(0)
    reference = parallel_stepper(simple_spread.parallel_env(N=4, continuous_actions=True), rng, low=0.0)
    rows: list[tuple[str, str, int, Callable[[int], int]]] = []
    for name in args.scenarios:
        module = SCENARIOS[name].module
        rows.append((name, "PettingZoo", 1, parallel_stepper(module.parallel_env(), rng, low=-1.0)))
        for n_envs in args.n_envs:
            rows.append((name, "VecEnv", n_envs, vec_stepper(make_vec_env(name, n_envs, seed=0), rng)))
    best_reference, best = 0.0, [0.0] * len(rows)
    with tqdm(total=args.repeats * (len(rows) + 1), desc="measuring", unit="env", disable=args.quiet) as bar:
        for _ in range(args.repeats):
            best_reference = max(best_reference, rate(reference, args.seconds))
            bar.update()
            for k, (_, _, _, run) in enumerate(rows):
                best[k] = max(best[k], rate(run, args.seconds))
                bar.update()
    return best_reference, [(name, face, n, steps) for (name, face, n, _), steps in zip(rows, best)]


def table(reference: float, rows: list[tuple[str, str, int, float]]) -> str:
    lines = [
        "| env | face | copies | steps/s | × mpe2 | required |",
        "|---|---|---:|---:|---:|---:|",
        f"| mpe2 `{SPREAD.split('.')[1]}` (N=4, continuous) | PettingZoo | 1 | {reference:,.0f} | 1.0 | reference |",
    ]
    for name, face, n_envs, steps in rows:
        ratio = steps / reference
        # The requirement for the vector env is stated at 64 copies.
        required = TARGETS[face] if (face == "PettingZoo" or n_envs == 64) else None
        verdict = "" if required is None else f"≥ {required:.0f} {'✓' if ratio >= required else '✗'}"
        lines.append(f"| `{name}` | {face} | {n_envs} | {steps:,.0f} | {ratio:,.1f} | {verdict} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=1.5, help="wall time per measurement (default 1.5)")
    parser.add_argument("--repeats", type=int, default=3, help="rounds; each env keeps its best (default 3)")
    parser.add_argument(
        "--n-envs", type=int, nargs="+", default=[16, 64, 256], help="vector env sizes (default 16 64 256)"
    )
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    parser.add_argument("--docs", type=Path, default=None, help="also write the table into this Markdown file")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args()
    if args.seconds <= 0 or args.repeats < 1 or min(args.n_envs) < 1:
        parser.error("--seconds must be positive, --repeats and --n-envs at least 1.")

    reference, rows = measure(args)
    command = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    machine = (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}"
    )
    result = table(reference, rows)
    print(result)
    if args.docs is not None:
        description = (
            "Steps per second of the four MPE scenarios (`sb3_adama.envs.mpe`) through their PettingZoo face "
            "(`<scenario>.parallel_env()`, one copy) and their SB3 vector env (`make_vec_env(name, n)`, counting "
            "each copy's step), as ratios to mpe2's "
            f"`{SPREAD.split('.')[1]}.parallel_env(N=4, continuous_actions=True)` measured in the same run. Random "
            "actions are drawn beforehand for every env; resets are included. "
            f"Best of {args.repeats} interleaved rounds of {args.seconds:g} s each."
        )
        write_benchmark(args.docs, SECTION, description, command, result, machine)


if __name__ == "__main__":
    main()
