#!/bin/bash
# Whether two commits train the same: three short MaMuJoCo runs (MADDPG with TD3's refinements in 4x2 Ant with the
# default controller, MADDPG with fixed Adam and DOP with the default in 2x3 HalfCheetah; 2,500 env steps, 2,000
# updates), at each commit in a temporary git worktree, and their evaluation returns compared to the last digit.
# Used before a stage reads runs that an older commit made (fig9 reads mujoco_learn's).
#
#   bash docs/results/same_across_commits.sh 596ade1 HEAD
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
[ $# -eq 2 ] || { echo "usage: $0 COMMIT_A COMMIT_B" >&2; exit 2; }
PY=${PY:-$PWD/.venv/bin/python}
work=$(mktemp -d)
trap 'for t in "$work"/tree_*; do git worktree remove --force "$t" 2>/dev/null || true; done; rm -rf "$work"' EXIT
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
runs=("maddpg sb3_adama/Ant-4x2-v0 adama_adam" "maddpg sb3_adama/HalfCheetah-2x3-v0 adam_fixed"
      "dop sb3_adama/HalfCheetah-2x3-v0 adama_adam")
commits=("$1" "$2")
for side in 0 1; do
    tree=$work/tree_$side
    git worktree add --detach -q "$tree" "${commits[$side]}"
    for spec in "${runs[@]}"; do
        read -r algo env method <<< "$spec"
        # The worktree's own package: python -m puts the working directory first on the path.
        (cd "$tree" && PYTHONPATH="$tree" "$PY" -m sb3_adama.experiments run --algo "$algo" --env "$env" \
            --conf-file "zoo_configs/${algo}_mujoco.yml" --seeds 1 --timesteps 2500 --eval-freq 1250 --eval-episodes 1 \
            --output "$work/out_$side" --no-save-model --no-progress-bar --workers 1 --methods "$method" \
            --hyperparams learning_starts=500 > "$work/log_$side" 2>&1) || { cat "$work/log_$side" >&2; exit 1; }
    done
done
status=0
for f in $(cd "$work/out_0" && find . -name evaluations.csv | sort); do
    # The steps, episodes and returns, not the wall times.
    if diff <(cut -d, -f1-3 "$work/out_0/$f") <(cut -d, -f1-3 "$work/out_1/$f") > /dev/null; then
        echo "same:    ${f#./}"
    else
        echo "differs: ${f#./}"; status=1
    fi
done
exit $status
