#!/usr/bin/env bash
# Check the README's two commands on every Python that pyproject.toml declares (its
# "Programming Language :: Python :: 3.X" classifiers: 3.11, 3.12, 3.13), as far as CI's
# time allows. The checkout's files (what a fresh clone would hold) are built into one wheel;
# for each version, in a fresh venv in a temp dir:
#   1. `pip install "<wheel>[test]"`: the test extra must install (a regular install, so the
#      wheel's contents, package data and py.typed included, are what is checked);
#   2. outside the repository: import vlcp_gym, agents, vlcp_bench, skills_lib, tasks (and
#      py.typed shipped); gym.make + reset + step of one task; one ReplanWrapper episode with
#      the embedded scripted model (max_steps=60, in the bubblewrap sandbox where bwrap exists);
#   3. the demo (scripts/demo.sh's sweep: vlcp/scripted, error rate 0.3, paper protocol, K=50
#      and K=T) on one task, alphabet_soup, instead of all 57;
#   4. the tests whose outcome can depend on the interpreter and its wheels, in a copy of the
#      checkout (TESTS below: the env, dm_control's reference math, which skips with its reason
#      where dm-control is not installed, the sandbox worker, the parsers, the skill library).
#      The full suite runs once, in scripts/test.sh; `.ci/run` names that version in
#      SUITE_DONE so that its subset is not run twice. The lint runs there too (ruff's and
#      mypy's findings do not depend on the interpreter: mypy checks as python_version 3.11).
# Then the version just below the declared range (3.10), where found, must be refused by pip.
#
#   bash scripts/check_pythons.sh                    # everything on every declared version
#   CHECK_PYTHONS="3.12 3.13" bash scripts/check_pythons.sh
#   SMOKE_FULL="3.11" bash scripts/check_pythons.sh  # steps 2-4 on 3.11, install + import on the rest
#   SUITE_DONE="3.11" bash scripts/check_pythons.sh  # the full suite ran on 3.11: skip step 4 there
#
# Interpreters are found as python3.X on PATH or under pyenv ($PYENV_ROOT/versions/3.X*).
# A declared version that cannot be found fails the check. pip's cache makes repeats fast.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
declared=$(sed -n 's/^ *"Programming Language :: Python :: \(3\.[0-9][0-9]*\)",$/\1/p' pyproject.toml | tr '\n' ' ')
if [ -z "$declared" ]; then
  echo "check_pythons: pyproject.toml declares no 'Programming Language :: Python :: 3.X' classifier" >&2; exit 1
fi
versions=${CHECK_PYTHONS:-$declared}
full=${SMOKE_FULL:-$versions}
suite_done=${SUITE_DONE:-}
TESTS="tests/test_env.py tests/test_skills_math.py tests/test_sandbox.py tests/test_units.py tests/test_skill_library.py"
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
          && "$venv/bin/vlcp-bench" run --suite alphabet_soup --model vlcp/scripted --error-rate 0.3 \
               --protocol paper --K 50 --K T --episodes 1 --workers 2 --out "$out" >"$work/bench-$v.log" 2>&1 \
          && test "$(grep -c . "$out/results.jsonl")" -eq 2 && grep -q "2 episodes, 0 with errors" "$work/bench-$v.log" \
          && test -s "$out/report.html"); then
      tail -n 30 "$work/bench-$v.log" >&2 2>/dev/null || true
      summary+=("$v: SMOKE FAILED"); status=1; continue
    fi
    echo "  the demo's sweep on alphabet_soup (vlcp/scripted, K=50 and K=T): ok"
    what+=" + smoke + demo"
    if [[ " $suite_done " == *" $v "* ]]; then
      echo "  tests: the full suite ran on $v (scripts/test.sh)"
    else
      tlog=$work/tests-$v.log
      # in the copy of the checkout (tests import tests/ helpers); -p no:cacheprovider: no .pytest_cache there
      if ! (cd "$src" && "$venv/bin/python" -m pytest -q -p no:cacheprovider $TESTS >"$tlog" 2>&1); then
        tail -n 40 "$tlog" >&2
        summary+=("$v: TESTS FAILED"); status=1; continue
      fi
      echo "  tests ($TESTS): $(tail -n 1 "$tlog" | tr -d '=' | sed 's/^ *//')"
      grep "^SKIPPED" "$tlog" | sed 's/^/    /' || true
      what+=" + tests"
    fi
  fi
  summary+=("$v: ok ($what; install ${t_install}s, total $((SECONDS - start))s)")
  rm -rf "$venv"
done

# Below the declared range: pip must refuse the wheel (requires-python), not install a broken one.
below=$(sed -n 's/^requires-python = ">=3\.\([0-9][0-9]*\)"$/\1/p' pyproject.toml)
if [ -n "$below" ] && py_below=$(find_python "3.$((below - 1))"); then
  v="3.$((below - 1))"
  if out=$("$py_below" -m pip install --dry-run --no-deps --ignore-installed "$wheel" 2>&1); then
    echo "check_pythons: pip on Python $v accepted the wheel, but requires-python says >=3.$below" >&2
    summary+=("$v (below the range): NOT REFUSED"); status=1
  elif grep -q "requires a different Python" <<<"$out"; then
    summary+=("$v (below the range): ok (pip refuses the wheel, as requires-python says)")
  else
    echo "$out" >&2
    summary+=("$v (below the range): pip failed for another reason"); status=1
  fi
fi

echo "check_pythons, per version:"
printf '  %s\n' "${summary[@]}"
passed=$(printf '%s\n' "${summary[@]}" | grep -c ": ok" || true)
echo "check_pythons: ${passed} passed, $(( ${#summary[@]} - passed )) failed"
exit $status
