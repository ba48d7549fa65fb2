#!/usr/bin/env bash
# Lint, format check and type check the whole tree: bash scripts/lint.sh
# Configuration: [tool.ruff] and [tool.mypy] in pyproject.toml. Runs every check, then exits
# non-zero if any of them found something (so one run shows all findings).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
if ! "$PY" -c "import ruff, mypy" 2>/dev/null; then
    echo "lint: ruff and mypy are missing from .venv; install the test extra: $PY -m pip install -e '.[test]'" >&2
    exit 2
fi
status=0
run() {
    echo "lint: $*"
    "$PY" -m "$@" || status=1
}
run ruff check --force-exclude .
run ruff format --check --force-exclude .
run mypy vlcp_gym agents skills_lib vlcp_bench tasks benchmarks
if [ "$status" -ne 0 ]; then
    echo "lint: FAILED (fixable by ruff: ruff check --fix . ; ruff format .)" >&2
else
    echo "lint: clean"
fi
exit "$status"
