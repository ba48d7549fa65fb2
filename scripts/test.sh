#!/usr/bin/env bash
# Set up (if needed), lint and type check, then run the test suite: bash scripts/test.sh [pytest args]
# The full run (no arguments, as in the README and .ci/run) lints the whole tree first
# (scripts/lint.sh: ruff check, ruff format --check, mypy); when it finds anything, the tests do not
# run and this fails. With pytest arguments (one file, -k ...) lint is skipped unless LINT=1.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export LITELLM_LOCAL_MODEL_COST_MAP=True
if [ "$#" -eq 0 ] || [ "${LINT:-0}" = 1 ]; then
  if ! bash scripts/lint.sh; then
    echo "test: lint or type check failed (above); the tests did not run" >&2
    exit 1
  fi
fi
exec .venv/bin/python -m pytest -q "$@"
