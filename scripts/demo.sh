#!/usr/bin/env bash
# Set up (if needed) and run the main job, the offline benchmark demo:
# the 57-task sweep with the embedded scripted coder (error model on), paper protocol, at K=50 and K=T.
#   bash scripts/demo.sh [extra vlcp-bench run options, e.g. --out runs/other]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export LITELLM_LOCAL_MODEL_COST_MAP=True
exec .venv/bin/vlcp-bench run --suite vlcp57 --model vlcp/scripted --error-rate 0.3 \
  --protocol paper --K 50 --K T --episodes 1 --workers 2 --out runs/demo "$@"
