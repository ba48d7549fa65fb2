"""Time the README's main job (the offline benchmark demo) and record its table.

    python -m benchmarks.demo_sweep [--out runs/demo]

Runs the same ``vlcp-bench run`` as ``scripts/demo.sh`` (without the set-up) into a
fresh output folder, measures the wall time and writes the printed summary into the
``demo_sweep`` section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

from benchmarks.report import machine, write_section

DEMO_ARGS = ["run", "--suite", "vlcp57", "--model", "vlcp/scripted", "--error-rate", "0.3",
             "--K", "50", "--K", "T", "--episodes", "1", "--workers", "2"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    args = parser.parse_args()
    if args.out.exists():
        shutil.rmtree(args.out)
    command = [sys.executable, "-m", "vlcp_bench.cli", *DEMO_ARGS, "--out", str(args.out)]
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    summary = (args.out / "summary.md").read_text().replace("## ", "### ")
    body = "\n".join([
        "## The README's main job: the offline benchmark demo (`benchmarks/demo_sweep.py`)",
        "",
        f"Command: `bash scripts/demo.sh`, i.e. `vlcp-bench {shlex.join(DEMO_ARGS)} --out {args.out}`; "
        f"timed by `python -m benchmarks.demo_sweep`; {machine()}.",
        "",
        f"**Wall time: {wall:.0f} s** for 114 episodes (target <= 600 s). Results of the embedded "
        "**scripted** coder, not of a language model.",
        "",
        summary,
    ])
    write_section("demo_sweep", body)
    print(body)


if __name__ == "__main__":
    main()
