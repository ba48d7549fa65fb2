"""Import time of ``vlcp_gym`` (registration only) in fresh interpreters.

    python -m benchmarks.import_time [--runs 15]

Each run is a new ``python -c`` that times ``import vlcp_gym`` with ``time.perf_counter``
(the interpreter's own start-up is not counted); the table gives the best, the median and
the worst run against the 0.5 s target of docs/benchmarks.md. A timing is a measurement,
not a test: under load it varies, so the test suite checks only what ``import vlcp_gym``
loads (tests/test_env.py), and this script records how long it takes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from benchmarks.report import machine, write_section

TARGET_S = 0.5
HEAVY = ("litellm", "agents", "skills_lib", "mujoco")
CODE = (
    "import json, sys, time; t = time.perf_counter(); import {module}; dt = time.perf_counter() - t; "
    "print(json.dumps([dt, [m for m in {heavy!r} if m in sys.modules]]))"
)


def time_import(module: str, runs: int) -> tuple[list[float], list[str]]:
    """Seconds per fresh-interpreter import of ``module`` and the heavy modules it loaded."""
    times, loaded = [], set()
    for _ in range(runs):
        out = subprocess.run(
            [sys.executable, "-c", CODE.format(module=module, heavy=HEAVY)], capture_output=True, text=True, check=True
        ).stdout
        dt, heavy = json.loads(out)
        times.append(dt)
        loaded.update(heavy)
    return times, sorted(loaded)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=15)
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    times, heavy = time_import("vlcp_gym", args.runs)
    load_after = os.getloadavg()[0]
    best, median, worst = min(times), statistics.median(times), max(times)
    lines = [
        "## Import time (`benchmarks/import_time.py`)",
        "",
        f"Command: `python -m benchmarks.import_time --runs {args.runs}`; {machine()}; "
        "`import vlcp_gym` in a fresh interpreter each run (interpreter start-up not counted).",
        "",
        "| import | best | median | worst | target | heavy modules loaded |",
        "|---|---|---|---|---|---|",
        f"| `vlcp_gym` | {best * 1000:.0f} ms | {median * 1000:.0f} ms | {worst * 1000:.0f} ms "
        f"| median < {TARGET_S * 1000:.0f} ms ({'met' if median < TARGET_S else 'MISSED'}) "
        f"| {', '.join(heavy) or 'none'} |",
        "",
        f"Load average of the machine (1 min, other jobs included): {load_before:.1f} before the runs, "
        f"{load_after:.1f} after; on a shared machine the median rises with it.",
    ]
    body = "\n".join(lines)
    write_section("import_time", body)
    print(body)


if __name__ == "__main__":
    main()
