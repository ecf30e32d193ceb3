#!/usr/bin/env bash
# Refresh the lock requirements/lock.txt: run the suite on the newest releases (scripts/test_latest.sh) and, only if
# it passes, write the versions it passed with. Commit the new lock with the change that needed it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/test_latest.sh
write_lock() {
    echo "# The exact versions the test suite last passed with (Python 3.11, Linux), written by"
    echo "# scripts/update_lock.sh. scripts/setup_env.sh installs them as pip constraints; setup.cfg keeps open ranges."
    "$1" -m pip freeze --all --exclude-editable | sed -E 's/^torch==([0-9.]+)\+cpu$/torch==\1/'
}
write_lock .venv-latest/bin/python > requirements/lock.txt
echo "wrote requirements/lock.txt ($(grep -vc '^#' requirements/lock.txt) packages)" >&2
