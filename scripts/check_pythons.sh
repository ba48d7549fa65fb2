#!/usr/bin/env bash
# Check the install on every Python that pyproject.toml declares (3.11, 3.12, 3.13).
# The checkout's files (what a fresh clone would hold) are built into one wheel; for each
# version: a fresh venv in a temp dir, `pip install "<wheel>[test]"` (a regular install, so
# the wheel's contents, package data and py.typed included, are what is checked), then a
# smoke check run outside the repository: import vlcp_gym, agents, vlcp_bench (and py.typed
# shipped); gym.make + reset + step of one task; one ReplanWrapper episode with the embedded
# scripted model (max_steps=60, in the bubblewrap sandbox where bwrap exists); and
# `vlcp-bench run --suite alphabet_soup --model expert`.
#
#   bash scripts/check_pythons.sh                    # full smoke on every version
#   CHECK_PYTHONS="3.12 3.13" bash scripts/check_pythons.sh
#   SMOKE_FULL="3.11" bash scripts/check_pythons.sh  # full smoke on 3.11, install + import on the rest
#
# Interpreters are found as python3.X on PATH or under pyenv ($PYENV_ROOT/versions/3.X*).
# A declared version that cannot be found fails the check. pip's cache makes repeats fast.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
versions=${CHECK_PYTHONS:-"3.11 3.12 3.13"}
full=${SMOKE_FULL:-$versions}
export LITELLM_LOCAL_MODEL_COST_MAP=True
export PIP_DISABLE_PIP_VERSION_CHECK=1

find_python() {
  local v=$1 root=${PYENV_ROOT:-$HOME/.pyenv} cand
  for cand in "$(command -v "python$v" 2>/dev/null || true)" "$root"/versions/"$v"*/bin/python"$v"; do
    [ -n "$cand" ] && [ -x "$cand" ] || continue
    if "$cand" -c "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$v'.split('.'))))" 2>/dev/null; then
      echo "$cand"; return 0
    fi
  done
  return 1
}

# Not under /tmp: the control-code sandbox (bubblewrap) gives the worker a private /tmp, so an
# interpreter that lives there cannot be started inside it.
cache=${XDG_CACHE_HOME:-$HOME/.cache}/vlcp-check-pythons
mkdir -p "$cache"
work=$(mktemp -d "$cache/run.XXXXXX")
trap 'rm -rf "$work"' EXIT

smoke_import='
import importlib.resources as res, sys
import vlcp_gym, agents, vlcp_bench, skills_lib, tasks
for pkg in ("vlcp_gym", "agents", "vlcp_bench", "skills_lib", "tasks"):
    assert res.files(pkg).joinpath("py.typed").is_file(), f"{pkg} ships no py.typed"
assert vlcp_gym.__file__.startswith(sys.prefix), f"imported {vlcp_gym.__file__}, not the installed copy"
print("  imports and py.typed: ok")
'
smoke_run='
import gymnasium as gym
import vlcp_gym
from agents import ReplanWrapper
env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
assert "ee_pos" in obs and "success" in info, sorted(info)
agent = ReplanWrapper(env, model="vlcp/scripted", K=50)
result = agent.run_episode(seed=0, max_steps=60)
assert result.steps <= 60, result.steps
from agents.sandbox import bwrap_path
mode = agent.sandbox.isolation
assert mode == "bwrap" or bwrap_path() is None, f"bubblewrap is installed but the sandbox fell back to {mode}"
agent.close()
print(f"  gym.make + reset + step, ReplanWrapper episode ({result.steps} steps, {result.replans} replans, "
      f"sandbox {mode}): ok")
'

# What a fresh clone holds (tracked and new, not ignored, files), built once into a wheel
# (pure Python: the same wheel installs on every version).
src=$work/src
mkdir -p "$src"
if git -C "$repo" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  git -C "$repo" ls-files -z --cached --others --exclude-standard \
    | (cd "$repo" && tar -cf - --null --ignore-failed-read -T - 2>/dev/null) | tar -xf - -C "$src"
else
  (cd "$repo" && tar -cf - --exclude=./.venv --exclude=./runs .) | tar -xf - -C "$src"
fi
first=""
for v in $versions; do first=$(find_python "$v") && break; done
if [ -z "$first" ]; then
  echo "check_pythons: none of Python $versions found" >&2; exit 1
fi
start=$SECONDS
if ! "$first" -m pip wheel -q --no-deps -w "$work/wheel" "$src" >"$work/wheel.log" 2>&1; then
  cat "$work/wheel.log" >&2; echo "check_pythons: building the wheel failed" >&2; exit 1
fi
wheel=$(ls "$work"/wheel/vlcp_gym-*.whl)
echo "check_pythons: built $(basename "$wheel") in $((SECONDS - start))s"

declare -a summary=()
status=0
for v in $versions; do
  start=$SECONDS
  if ! py=$(find_python "$v"); then
    echo "check_pythons: Python $v not found (python$v on PATH or pyenv)" >&2
    summary+=("$v: NOT FOUND"); status=1; continue
  fi
  echo "== Python $v ($py)"
  venv=$work/venv-$v
  "$py" -m venv "$venv"
  log=$work/pip-$v.log
  if ! "$venv/bin/python" -m pip install -q "$wheel[test]" >"$log" 2>&1; then
    grep -v "^WARNING: Location" "$log" >&2 || true
    echo "check_pythons: pip install failed on Python $v" >&2
    summary+=("$v: INSTALL FAILED"); status=1; continue
  fi
  t_install=$((SECONDS - start))
  what="install"
  # run from the temp dir so that the installed copy, not the checkout, is imported
  if ! (cd "$work" && "$venv/bin/python" -c "$smoke_import"); then
    summary+=("$v: IMPORT FAILED"); status=1; continue
  fi
  what+=" + import"
  if [[ " $full " == *" $v "* ]]; then
    out=$work/bench-$v
    if ! (cd "$work" && "$venv/bin/python" -c "$smoke_run" \
          && "$venv/bin/vlcp-bench" run --suite alphabet_soup --model expert --out "$out" >"$work/bench-$v.log" 2>&1 \
          && test -s "$out/results.jsonl"); then
      tail -n 30 "$work/bench-$v.log" >&2 2>/dev/null || true
      summary+=("$v: SMOKE FAILED"); status=1; continue
    fi
    echo "  vlcp-bench run --suite alphabet_soup --model expert: ok"
    what+=" + smoke"
  fi
  summary+=("$v: ok ($what; install ${t_install}s, total $((SECONDS - start))s)")
  rm -rf "$venv"
done

echo "check_pythons, per version:"
printf '  %s\n' "${summary[@]}"
passed=$(printf '%s\n' "${summary[@]}" | grep -c ": ok" || true)
echo "check_pythons: ${passed} passed, $(( ${#summary[@]} - passed )) failed"
exit $status
