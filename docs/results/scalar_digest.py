"""
Keep what the study reads from its runs' tensorboard logs, which are not committed (hundreds of MB a MuJoCo run) and
are lost with the machine that trained them: for every finished run under a stage's folder that still has its logs,

- ``scalars.csv``: the learning rates and AdaMa's critic contribution binned to 1000 points per tag
  (``sb3_adama.plot.write_scalar_digest``), from which ``python -m sb3_adama.plot`` draws the run as it would from
  its logs at its default ``--points``;
- ``rates.json``: the exact numbers of auto_m.py (m chosen, mean l_c and ||l_a|| over the last 80% of the logged
  updates) and of contributions.py (the phases' medians of c / m and the shares at l_c's floor and ceiling, at
  ε = 0.05 and 0.1), which read it for a run whose logs are gone.

An unfinished run with a portable checkpoint (``python -m sb3_adama.experiments portable``), which another machine
is to continue, gets ``scalars_carried.npz`` instead: the same tags as logged so far, every value, read as the run's
first event file there, so that its digest covers the whole run once it finishes.

Run by ``bash docs/results/run_study.sh save`` before it copies the runs to docs/results/raw:

    python docs/results/scalar_digest.py runs/study
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from sb3_adama.plot import CARRIED, DIGEST, write_carried_scalars, write_scalar_digest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from auto_m import run_rates  # noqa: E402
from contributions import run_phase_stats  # noqa: E402

EPSILONS = (0.05, 0.1)
# What the study's tables and figures read (auto_m.py, contributions.py, `plot` rates, actor-rates and
# critic-contribution): digested for a finished run, carried whole with an unfinished one (at 1.5e5 Ant steps,
# 2.9 MB where every lr/ and adama/ tag would be 5.7 MB).
TAGS = ("lr/critic", "lr/actor_norm", "lr/actor_direction/", "adama/m", "adama/critic_contribution")


def digest(run_dir: pathlib.Path) -> bool:
    """Write the run's scalars.csv and rates.json from its logs; False where it has no logs (nothing written)."""
    if not any(run_dir.glob("tb/**/events.out.tfevents.*")) and not (run_dir / CARRIED).is_file():
        return False
    write_scalar_digest(run_dir, TAGS)
    kept = {
        "rates": run_rates(run_dir),
        "phases": {repr(epsilon): run_phase_stats(run_dir, epsilon) for epsilon in EPSILONS},
    }
    fresh = run_dir / "rates.json.tmp"
    fresh.write_text(json.dumps(kept, indent=1) + "\n")
    fresh.replace(run_dir / "rates.json")
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", type=pathlib.Path, help="a folder of `experiments run` outputs (searched below)")
    parser.add_argument("--again", action="store_true", help="rewrite the digests already written")
    args = parser.parse_args(argv)
    written = carried = 0
    for config in sorted(args.input.glob("**/config.json")):
        run_dir = config.parent
        if not (run_dir / "done.json").is_file():
            # A run still training: its logs grow. One to be continued elsewhere carries them.
            if (run_dir / "checkpoint.portable").is_dir() and write_carried_scalars(run_dir, TAGS):
                carried += 1
            continue
        if not args.again and (run_dir / "rates.json").is_file() and (run_dir / DIGEST).is_file():
            continue
        written += digest(run_dir)
    print(
        f"scalar_digest: {written} run(s) digested, {carried} unfinished run(s)' scalars carried ({CARRIED}) under "
        f"{args.input}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
