"""Reading a run's tensorboard scalars: ``sb3_adama.plot.read_scalars`` against tensorboard's ``EventAccumulator``.

    python benchmarks/tb_read.py                  # 100,000 logged updates, 8 scalars each, in 1 and 4 files
    python benchmarks/tb_read.py --updates 20000  # quicker
    python benchmarks/tb_read.py --docs docs/BENCHMARKS.md

The study's figures and tables (``auto_m.py``, ``contributions.py``, ``plot rates``) read every logged update of a
run: a 3·10⁵-step MuJoCo run with one update per step logs about 4·10⁶ values in ~220 MB. The log is written here
with torch's ``SummaryWriter`` (as SB3 writes it), in one file or split over several files of one folder, as a run
resumed from its checkpoints leaves it. ``EventAccumulator`` is read once per folder (``size_guidance`` 0: every
value kept), the way it reads a folder correctly; ``read_scalars`` reads each file once. Both return the same
values (checked before timing).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sb3_adama.plot import read_scalars  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_section import write_benchmark  # noqa: E402

SECTION = "## Reading a run's tensorboard log"
TAGS = ["lr/critic", "lr/actor_norm", "adama/critic_contribution", "adama/m"] + [
    f"lr/actor/agent_{i}" for i in range(4)
]


def write_log(folder: Path, updates: int, files: int) -> None:
    from torch.utils.tensorboard import SummaryWriter

    rng = np.random.default_rng(0)
    values = rng.random((updates, len(TAGS)))
    per_file = -(-updates // files)
    for start in range(0, updates, per_file):
        writer = SummaryWriter(str(folder))
        for step in range(start, min(start + per_file, updates)):
            for tag, value in zip(TAGS, values[step]):
                writer.add_scalar(tag, value, step)
        writer.close()
        time.sleep(1.1)  # one file per second: tensorboard names them by the second


def accumulator_read(folder: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    accumulator.Reload()
    out = {}
    for tag in accumulator.Tags()["scalars"]:
        events = accumulator.Scalars(tag)
        out[tag] = (np.array([e.step for e in events], dtype=float), np.array([e.value for e in events], dtype=float))
    return out


def timed(function, folder: Path) -> tuple[float, dict]:
    start = time.perf_counter()
    result = function(folder)
    return time.perf_counter() - start, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=100_000, help="logged updates (default: %(default)s)")
    parser.add_argument("--docs", type=Path, help="also write the table under its heading of a Markdown file")
    args = parser.parse_args()
    th.set_num_threads(1)
    rows = []
    for files in (1, 4):
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "tb" / "run_1"
            write_log(folder, args.updates, files)
            size = sum(path.stat().st_size for path in folder.iterdir()) / 2**20
            baseline_seconds, baseline = timed(accumulator_read, folder)
            ours_seconds, ours = timed(lambda f: read_scalars(f, ["lr/", "adama/"]), folder)
            assert sorted(baseline) == sorted(ours) and all(
                np.array_equal(baseline[tag][0], ours[tag][0]) and np.allclose(baseline[tag][1], ours[tag][1])
                for tag in ours
            ), "the two readers disagree"
            rows.append((files, size, baseline_seconds, ours_seconds))
            print(f"{files} file(s): done", file=sys.stderr)
    lines = [
        "| files | MB | values | EventAccumulator (s) | read_scalars (s) | ratio |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for files, size, baseline_seconds, ours_seconds in rows:
        lines.append(
            f"| {files} | {size:.1f} | {args.updates * len(TAGS):,} | {baseline_seconds:.1f} | {ours_seconds:.1f} "
            f"| {baseline_seconds / ours_seconds:.1f}x |"
        )
    result = "\n".join(lines)
    print(result)
    if args.docs is not None:
        command = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
        machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {th.__version__}"
        description = (
            f"Reading every scalar of a tensorboard log of {args.updates:,} updates × {len(TAGS)} scalars (as the "
            "study's tables and figures read a run), with tensorboard's `EventAccumulator` (one pass over the folder) "
            "and with `sb3_adama.plot.read_scalars` (each file once, its own framing, tensorboard's protobuf parser): "
            "in one file and split over four, as a resumed run leaves it. Wall seconds, one process; the two readers "
            "run one after the other under the same load, so the ratio is the measurement. Before session 12, "
            "`read_scalars` read a folder with `EventAccumulator` once for every event file in it: a run of k files "
            "took about k times the first column (and counted every value k times; see docs/RESULTS.md)."
        )
        write_benchmark(args.docs, SECTION, description, command, result, machine)


if __name__ == "__main__":
    main()
