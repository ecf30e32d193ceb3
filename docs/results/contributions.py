"""
The critic's contribution against AdaMa's m, phase by phase of training: for every (env, method) of a stage, the
median over the logged updates of each phase of `critic_contribution / m` (the quantity eq. (2) clips to
[ε, 1 − ε]), and the share of those updates where the clip holds l_c at its floor (ratio < ε) or its ceiling
(ratio > 1 − ε). Each cell is the median over seeds (``--per-seed``: one row per run, its seed in the seeds
column), over the finished runs (``--running``: and the runs still training). Reads the runs' tensorboard logs
(adama/critic_contribution, adama/m), or where they are gone the numbers docs/results/scalar_digest.py kept from
them (rates.json, at the ε it kept them for):

    python docs/results/contributions.py runs/study/mpe --methods adama --epsilon 0.1
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

from sb3_adama.experiments.config import env_label, env_sort_key
from sb3_adama.plot import read_scalars, run_folders

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from auto_m import read_digest  # noqa: E402

# Phases as fractions of the run's logged updates; the study's MPE runs anneal exploration over their first 20%.
PHASES = ((0.0, 0.05), (0.05, 0.2), (0.2, 0.6), (0.6, 1.0))


def phase_stats(ratio: np.ndarray, epsilon: float) -> list[tuple[float, float, float]]:
    """(median ratio, share below ε, share above 1 − ε) in each phase."""
    out = []
    for start, stop in PHASES:
        part = ratio[int(start * len(ratio)) : max(int(stop * len(ratio)), int(start * len(ratio)) + 1)]
        out.append((float(np.median(part)), float(np.mean(part < epsilon)), float(np.mean(part > 1 - epsilon))))
    return out


def run_phase_stats(run_dir: pathlib.Path, epsilon: float) -> list[tuple[float, float, float]] | None:
    """:func:`phase_stats` of one run's critic contribution / m, or None without them (or not kept at epsilon)."""
    digest = read_digest(run_dir)
    if digest is not None:
        stats = digest.get("phases", {}).get(repr(float(epsilon)))
        return [tuple(phase) for phase in stats] if stats is not None else None
    scalars = read_scalars(run_dir, ["adama/critic_contribution", "adama/m"])
    if "adama/m" not in scalars or "adama/critic_contribution" not in scalars:
        return None
    m = float(scalars["adama/m"][1][-1])
    return phase_stats(scalars["adama/critic_contribution"][1] / m, epsilon)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", type=pathlib.Path, help="an `experiments run` output folder")
    parser.add_argument("--methods", default="adama", help="comma-separated methods (default: %(default)s)")
    parser.add_argument("--epsilon", type=float, default=0.1, help="AdaMa's ε (default: %(default)s)")
    parser.add_argument("--per-seed", action="store_true", help="one row per run instead of the median over seeds")
    parser.add_argument("--running", action="store_true", help="also the runs still training (their updates so far)")
    args = parser.parse_args()
    methods = args.methods.split(",")
    # Keyed by (algo, env, method), and by the seed too with --per-seed.
    rows: dict[tuple, list[list[tuple[float, float, float]]]] = {}
    for run_dir, settings in run_folders(args.input):
        if settings["method"] not in methods or not ((run_dir / "done.json").is_file() or args.running):
            continue
        stats = run_phase_stats(run_dir, args.epsilon)
        if stats is not None:
            key = (settings.get("algo", "maddpg"), settings["env"], settings["method"])
            if args.per_seed:
                key += (int(settings["seed"]),)
            rows.setdefault(key, []).append(stats)
    names = [f"{start:.0%}–{stop:.0%}" for start, stop in PHASES]
    print(
        f"Median of critic contribution / m per phase of the logged updates (in brackets: % of updates with l_c at "
        f"its floor, ratio < ε = {args.epsilon:g} / at its ceiling, ratio > 1 − ε); "
        + ("one row per seed.\n" if args.per_seed else "median over seeds.\n")
    )
    algos = {key[0] for key in rows}
    print(f"| env | method | {'seed' if args.per_seed else 'seeds'} | " + " | ".join(names) + " |")
    print("|---|---|---:|" + "---:|" * len(names))
    for key in sorted(rows, key=lambda key: (env_sort_key(key[1]), key)):
        algo, env, method = key[:3]
        stats = np.median(np.array(rows[key]), axis=0)  # (phase, stat) over seeds
        cells = [f"{median:.3g} ({100 * low:.0f} / {100 * high:.0f})" for median, low, high in stats]
        name = f"{algo.upper()} {method}" if len(algos) > 1 else method
        seeds = key[3] if args.per_seed else len(rows[key])
        print(f"| {env_label(env)} | {name} | {seeds} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
