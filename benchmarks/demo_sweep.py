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

DEMO_ARGS = [
    "run",
    "--suite",
    "vlcp57",
    "--model",
    "vlcp/scripted",
    "--error-rate",
    "0.3",
    "--protocol",
    "paper",
    "--K",
    "50",
    "--K",
    "T",
    "--episodes",
    "1",
    "--workers",
    "2",
]
"""The README's main job (``scripts/demo.sh``): the paper protocol."""
FULL_ARGS = [a if a != "paper" else "full" for a in DEMO_ARGS]
"""The same sweep under the ``full`` protocol, for comparison."""


def sweep(args: list[str], out: Path) -> tuple[float, int, str]:
    """Run one sweep into a fresh ``out``: (wall time s, episodes, summary Markdown)."""
    if out.exists():
        shutil.rmtree(out)
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "vlcp_bench.cli", *args, "--out", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - start
    episodes = sum(1 for _ in open(out / "results.jsonl"))
    return wall, episodes, (out / "summary.md").read_text().replace("## ", "#### ")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    args = parser.parse_args()
    parts = [
        "## The README's main job: the offline benchmark demo (`benchmarks/demo_sweep.py`)",
        "",
        f"Timed by `python -m benchmarks.demo_sweep`; {machine()}. Results of the embedded **scripted** coder, "
        "not of a language model.",
        "",
    ]
    for title, sweep_args, out in (
        ("Paper protocol (the demo: `bash scripts/demo.sh`)", DEMO_ARGS, args.out),
        ("Full protocol (for comparison)", FULL_ARGS, args.out.with_name(args.out.name + "_full")),
    ):
        wall, episodes, summary = sweep(sweep_args, out)
        parts += [
            f"### {title}",
            "",
            f"Command: `vlcp-bench {shlex.join(sweep_args)} --out {out}`.",
            "",
            f"**Wall time: {wall:.0f} s** for {episodes} episodes.",
            "",
            summary,
            "",
        ]
    body = "\n".join(parts)
    write_section("demo_sweep", body)
    print(body)


if __name__ == "__main__":
    main()
