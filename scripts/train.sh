#!/usr/bin/env bash
# Set up .venv (first run only) and train MADDPG with AdaMa on the built-in "going together" task.
# Arguments go to `python -m sb3_adama.train` (see --help); by default the model and its tensorboard logs
# are written to runs/quickstart/.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup_env.sh tests
# The quick start again, over its first model: `bash scripts/train.sh --overwrite`.
if [ "$#" -eq 0 ] || { [ "$#" -eq 1 ] && [ "$1" = "--overwrite" ]; }; then
    set -- --env sb3_adama/GoingTogether-v0 --timesteps 30000 --output runs/quickstart \
        --hyperparams exploration_episodes=1000 "$@"
fi
exec .venv/bin/python -m sb3_adama.train "$@"
