#!/usr/bin/env bash
# Set up (if needed) and run the main job: bash scripts/demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export LITELLM_LOCAL_MODEL_COST_MAP=True
exec .venv/bin/python examples/run_episode.py "$@"
