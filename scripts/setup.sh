#!/usr/bin/env bash
# Idempotent set-up: system GL libraries for headless rendering, a virtualenv, the project.
# Usage: bash scripts/setup.sh   (the test and demo scripts call it first)
set -euo pipefail
cd "$(dirname "$0")/.."

# --- system packages: Mesa EGL (MuJoCo renders without a display), Chromium, bubblewrap ---
declare -A provides=(
  [libEGL.so.1]=libegl1 [libEGL_mesa.so.0]=libegl-mesa0 [libgbm.so.1]=libgbm1
  [libOpenGL.so.0]=libopengl0 [libGL.so.1]=libgl1
  [libseccomp.so.2]=libseccomp2
)
missing=()
# read once: `ldconfig -p | grep -q` under pipefail fails at random (grep -q exits first, SIGPIPE)
libs=$(ldconfig -p 2>/dev/null || true)
for lib in "${!provides[@]}"; do
  grep -qF "$lib" <<<"$libs" || missing+=("${provides[$lib]}")
done
ls /usr/lib/*/dri/swrast_dri.so /usr/lib/*/dri/kms_swrast_dri.so >/dev/null 2>&1 || missing+=(libgl1-mesa-dri)
# Debian's Chromium: the tests open the benchmark's HTML report in it, headless.
command -v chromium >/dev/null || missing+=(chromium)
# bubblewrap: the sandbox that generated control code runs in (agents/sandbox.py; without
# it the sandbox falls back to resource limits only, with a warning).
command -v bwrap >/dev/null || missing+=(bubblewrap)
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${missing[*]}"
  sudo_cmd=""; [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  if ! command -v apt-get >/dev/null; then
    echo "setup: apt-get not found; install the EGL/Mesa packages (${missing[*]}) with your package manager" >&2
    exit 1
  fi
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# --- virtualenv with the project (reinstalled only when pyproject.toml changes) ---
# PYTHON=python3.12 bash scripts/setup.sh picks the interpreter: 3.11, 3.12 and 3.13 are
# tested (pyproject.toml). An existing .venv is kept, whatever it was made with.
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  if ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] < (3, 11))' 2>/dev/null; then
    echo "setup: $PY is $("$PY" --version 2>&1); VLCP-Gym needs Python 3.11 or newer (3.11-3.13 are tested):" \
         "set PYTHON=python3.12, say" >&2
    exit 1
  fi
  "$PY" -c 'import sys; sys.exit(sys.version_info[:2] > (3, 13))' \
    || echo "setup: warning: $("$PY" --version) is newer than the tested 3.11-3.13" >&2
  "$PY" -m venv .venv
elif [ -n "${PYTHON:-}" ]; then
  have=$(.venv/bin/python -c 'import sys; print("%d.%d" % sys.version_info[:2])')
  asked=$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null || echo "?")
  [ "$have" = "$asked" ] || echo "setup: warning: .venv has Python $have, not $PYTHON ($asked); keeping it" \
    "(rm -rf .venv to rebuild it with $PYTHON)" >&2
fi
stamp=.venv/.vlcp-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing the project into .venv with $(.venv/bin/python --version) (first run takes a minute)"
  # pip's own exit status decides; only the harmless "WARNING: Location" lines are dropped.
  pip_quiet() {
    set +e
    .venv/bin/python -m pip "$@" 2>&1 | { grep -v "^WARNING: Location" || true; }
    local rc=${PIPESTATUS[0]}
    set -e
    if [ "$rc" -ne 0 ]; then
      echo "setup: 'pip $*' failed (exit $rc) with $(.venv/bin/python --version); see pip's output above" >&2
      exit "$rc"
    fi
  }
  pip_quiet install -q --upgrade pip
  pip_quiet install -q -e ".[test]"
  .venv/bin/python -c "import vlcp_gym, agents, skills_lib, vlcp_bench" # fail loudly if the install did not work
  echo "$want" > "$stamp"
fi
