#!/usr/bin/env bash
# Set up (if needed), lint and type check, then run the test suite: bash scripts/test.sh [pytest args]
# The lint step (scripts/lint.sh: ruff check, ruff format --check, mypy) runs first, on the whole
# tree, whatever the pytest arguments; when it finds anything, the tests do not run and this fails.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export LITELLM_LOCAL_MODEL_COST_MAP=True
if ! bash scripts/lint.sh; then
  echo "test: lint or type check failed (above); the tests did not run" >&2
  exit 1
fi
exec .venv/bin/python -m pytest -q "$@"
