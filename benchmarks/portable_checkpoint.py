"""What a portable checkpoint saves and costs, against the checkpoint it is made from, in the MuJoCo tasks.

    python benchmarks/portable_checkpoint.py                     # 20,000 env steps per robot
    python benchmarks/portable_checkpoint.py --steps 5000 --docs docs/BENCHMARKS.md

For each robot (2x3 HalfCheetah, 4x2 Ant) and algorithm, a model of the learning configs
(``zoo_configs/<algo>_mujoco.yml``, through ``learning_kwargs``) on the runner's replayable env collects ``--steps``
env steps, then the runner's checkpoint of it is written (learning starts 50 steps before it: the buffer fills with
random actions, and the optimizers have states to save; a checkpoint's size does not depend on how far the weights
have learnt). Then, side by side: the sizes on disk of ``checkpoint/`` and ``checkpoint.portable/`` (``python -m
sb3_adama.experiments portable``) and their bytes per env step (the model's share does not grow with the steps, the
buffer's does), the seconds to make the portable copy, and the seconds per env step to rebuild the buffer from it
(``replay_buffer``), with whether the rebuilt buffer is the checkpoint's bit for bit.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sb3_adama.envs.mamujoco import learning_kwargs  # noqa: E402
from sb3_adama.envs.registry import make_env  # noqa: E402
from sb3_adama.experiments.checkpoints import (  # noqa: E402
    ReplayableEnv,
    check_checkpoint,
    replay_buffer,
    write_checkpoint,
    write_portable,
)
from sb3_adama.experiments.config import algorithm_class  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_section import write_benchmark  # noqa: E402

SECTION = "## Portable checkpoints"
ROOT = Path(__file__).resolve().parents[1]
TASKS = ("sb3_adama/HalfCheetah-2x3-v0", "sb3_adama/Ant-4x2-v0")


def size(folder: Path) -> int:
    return sum(path.stat().st_size for path in folder.iterdir())


def measure(algo: str, env_id: str, steps: int, run_dir: Path) -> list[str]:
    # Learning starts 50 steps before the checkpoint: the optimizers' states exist (and are saved), at a cost of
    # 50 gradient steps.
    kwargs = {**learning_kwargs(algo, env_id), "learning_starts": steps - 50, "seed": 0}
    env = make_env(env_id, 1, 0, {}, wrapper=ReplayableEnv)
    model = algorithm_class(algo)("MlpPolicy", env, **kwargs)
    model.learn(steps)
    run_dir.mkdir(parents=True)
    write_checkpoint(run_dir, model, env, {}, settings=None)
    env.close()
    full = run_dir / "checkpoint"
    start = time.perf_counter()
    portable = write_portable(run_dir)
    made = time.perf_counter() - start
    env = make_env(env_id, 1, 0, {}, wrapper=ReplayableEnv)
    model = algorithm_class(algo).load(portable / "model.zip", env=env, force_reset=False)
    start = time.perf_counter()
    differ = replay_buffer(model, env, check_checkpoint(portable, check_settings=False), 0)
    replayed = time.perf_counter() - start
    env.close()
    full_size, portable_size = size(full), size(portable)
    model_size = (portable / "model.zip").stat().st_size
    robot = env_id.split("/")[1].rsplit("-", 1)[0].replace("-", " ")
    return [
        algo.upper(), robot, f"{steps:,}", f"{full_size / 1e6:.1f}", f"{portable_size / 1e6:.1f}",
        f"{model_size / 1e6:.1f}", f"{(full_size - model_size) / steps:,.0f}",
        f"{(portable_size - model_size) / steps:,.0f}", f"{made:.2f}", f"{1e3 * replayed / steps:.2f}",
        "yes" if not differ else "no: " + ", ".join(differ),
    ]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000, help="env steps before the checkpoint")
    parser.add_argument("--algos", default="maddpg,dop", help="comma-separated algorithms (default: %(default)s)")
    parser.add_argument("--docs", type=Path, help="write the table into this Markdown file's section")
    args = parser.parse_args()
    th.set_num_threads(1)
    header = [
        "algorithm", "robot", "env steps", "checkpoint (MB)", "portable (MB)", "of which the model (MB)",
        "checkpoint bytes / step", "portable bytes / step", "made in (s)", "replay (ms / step)", "bit for bit",
    ]  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for algo in args.algos.split(","):
            for env_id in TASKS:
                rows.append(measure(algo, env_id, args.steps, Path(scratch) / f"{algo}-{env_id.replace('/', '-')}"))
                print(" | ".join(rows[-1]), file=sys.stderr)
    table = "\n".join(
        ["| " + " | ".join(header) + " |", "|" + "---|" * 2 + "---:|" * (len(header) - 3) + "---|"]
        + ["| " + " | ".join(row) + " |" for row in rows]
    )
    print(table)
    if args.docs:
        machine = f"{platform.machine()}, {os.cpu_count()} cores, torch {th.__version__}, 1 torch thread"
        description = (
            "A run's checkpoint against its portable copy (`python -m sb3_adama.experiments portable`: the model, "
            "the env's state and the replay buffer's actions), in the MuJoCo learning configs, and what rebuilding "
            "the buffer from the actions costs when the run continues from it (the env stepped through them again)."
        )
        command = f"python benchmarks/portable_checkpoint.py --steps {args.steps} --docs {args.docs}"
        write_benchmark(args.docs, SECTION, description, command, table, machine)


if __name__ == "__main__":
    main()
