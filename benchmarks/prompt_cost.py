"""The prompt's growth and cache reads per replan, measured on 10-replan episodes.

    python -m benchmarks.prompt_cost [--suite ObjectPicks] [--out runs/prompt_cost]

Runs ``vlcp/hold`` (a null model on the offline provider: a fixed hold-still reply, so
every episode runs all 10 replans at K=50) under both protocols and writes the summary's
"Prompt growth and caching" table into the ``prompt_cost`` section of docs/benchmarks.md.
The budgets (issue 11): a request grows per replan by at most the last reply plus 1k
tokens, and the median cached fraction of the calls after the first is at least 0.85.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from benchmarks.report import machine, write_section


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--suite", default="ObjectPicks")
    parser.add_argument("--out", type=Path, default=Path("runs/prompt_cost"))
    args = parser.parse_args()
    if args.out.exists():
        shutil.rmtree(args.out)
    run = [
        "run",
        "--suite",
        args.suite,
        "--model",
        "vlcp/hold",
        "--K",
        "50",
        "--protocol",
        "paper",
        "--protocol",
        "full",
        "--workers",
        "2",
        "--out",
        str(args.out),
    ]
    subprocess.run([sys.executable, "-m", "vlcp_bench.cli", *run], check=True, capture_output=True)
    summary = (args.out / "summary.md").read_text()
    table = summary[summary.index("## Prompt growth") : summary.index("## Failures")].strip()
    cost = summary[summary.index("## Cost per replan") : summary.index("## Prompt growth")].strip()
    body = "\n".join(
        [
            "## Prompt growth and caching per replan (`benchmarks/prompt_cost.py`)",
            "",
            f"Command: `python -m benchmarks.prompt_cost --suite {args.suite}`, i.e. `vlcp-bench {' '.join(run)}`; "
            f"{machine()}. `vlcp/hold` answers the same 44-token hold-still program every time, so each episode "
            "runs 10 replans. Token counts are the offline provider's (litellm's Claude tokenizer; images as "
            "Claude bills them, width x height / 750) and its simulated prompt cache.",
            "",
            "Budgets: growth per replan <= the last reply + 1,000 tokens; median cached fraction of the calls after "
            "the first >= 0.85.",
            "",
            table.replace("## ", "### "),
            "",
            cost.replace("## ", "### "),
        ]
    )
    write_section("prompt_cost", body)
    print(body)


if __name__ == "__main__":
    main()
