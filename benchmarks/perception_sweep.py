"""Where closed loop starts to matter: vlcp57 under each perception mode, K=50 against K=T.

    python -m benchmarks.perception_sweep [--episodes 2] [--workers 2] [--modes noisy vision+masks]
                                          [--out runs/perception]

Runs the embedded scripted coder (error rate 0, paper protocol) at K=50 and K=T and the
privileged expert (the reference: it acts on the truth in every mode) on vlcp57, through
``vlcp-bench``'s runner, one resumable folder per mode, and writes the table into the
``perception_sweep`` section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

from benchmarks.report import DOC, machine, write_section
from tasks import all_tasks
from vlcp_bench.analysis import format_rate, summarize
from vlcp_bench.jobs import Condition, make_jobs
from vlcp_bench.runner import run_sweep
from vlcp_gym.registration import HORIZON

MODES = ("privileged", "noisy", "vision", "vision+masks")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--modes", nargs="+", default=list(MODES), choices=MODES, help="the first mode also runs the expert"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/perception"))
    args = parser.parse_args()
    tasks = [t for t in all_tasks() if t.vlcp57]
    lines = [
        "| perception | expert (privileged) | scripted K=50 | scripted K=T | intervals apart? | wall s |",
        "|---|---|---|---|---|---|",
    ]
    kept = _kept_rows(set(args.modes))
    expert = None
    for mode in args.modes:
        conditions = [Condition("vlcp/scripted", k, perception=mode) for k in (50, HORIZON)]
        if expert is None:  # it acts on the truth, and every mode has the same true scenes: run it once
            conditions.append(Condition("expert", HORIZON, perception=mode))
        jobs = make_jobs(tasks, conditions, args.episodes, 0)
        out = args.out / mode.replace("+", "_")
        start = time.perf_counter()
        store = run_sweep(jobs, out, workers=args.workers)
        wall = time.perf_counter() - start
        keys = {job.key for job in jobs}
        summary = summarize([r for r in store.rows() if r["key"] in keys])
        pooled = {(c["model"], c["K"]): c["success"]["pooled"] for c in summary["conditions"]}
        expert = pooled.get(("expert", HORIZON), expert)
        closed, open_loop = pooled.get(("vlcp/scripted", 50)), pooled.get(("vlcp/scripted", HORIZON))
        apart = "yes" if closed and open_loop and closed["ci_low"] > open_loop["ci_high"] else "no"
        cells = " | ".join(format_rate(rate) for rate in (expert, closed, open_loop))
        lines.append(f"| {mode} | {cells} | {apart} | {wall:.0f} |")
        print(lines[-1], flush=True)
    rows = {line.split("|")[1].strip(): line for line in lines[2:] + list(kept.values())}
    lines[2:] = [rows[mode] for mode in MODES if mode in rows]
    earlier = [mode for mode in MODES if mode in kept]
    body = "\n".join(
        [
            "## Perception: where closed loop starts to matter (`benchmarks/perception_sweep.py`)",
            "",
            f"Command: `python -m benchmarks.perception_sweep --episodes {args.episodes} --workers {args.workers} "
            f"--modes {' '.join(args.modes)}`; {machine()}. vlcp57, seeds 0..{args.episodes - 1} per task, the "
            "paper protocol, the scripted coder with its error model off (error rate 0); pooled success with "
            "Wilson 95% intervals. The expert acts on the true state in every mode (the reference); the modes share "
            "the true scenes seed for seed (the noise has its own random stream), so it runs once. These are "
            "**scripted** results, not a language model's.",
            "",
            *lines,
            "",
            *(
                [
                    f"The {', '.join(earlier)} row(s) are kept from an earlier run of this script (another code "
                    "version: see the note below); the command above reran the others.",
                    "",
                ]
                if earlier
                else []
            ),
            "Under `noisy` the scripted coder plans on the reported poses; in closed loop it reads a miss at the "
            "next replan and retries around the estimate (along the fingers' closing line first; for a handle, "
            "further out when the descent stopped on the fixture, sideways when a fingertip came down on the "
            "handle). Under `vision+masks` its program localizes, each step, the goal's objects, the top of a "
            "fixture it puts something on and the handles of the parts it moves from the masks and depth "
            "(`docs/perception.md`), and learns of a miss from what the program printed. In open loop a miss "
            "holds the hand for a replan that never comes. Under `vision` (no masks) it has no detector and "
            "holds still: that row is the floor.",
        ]
    )
    write_section("perception_sweep", body)
    print(body)


def _kept_rows(rerun: set[str]) -> dict[str, str]:
    """``{mode: table row}`` of the modes in the section now that this run does not redo (kept as they are)."""
    text = DOC.read_text() if DOC.exists() else ""
    section = re.search(r"<!-- perception_sweep:start -->(.*?)<!-- perception_sweep:end -->", text, re.S)
    rows = {}
    for line in (section.group(1) if section else "").splitlines():
        cells = line.split("|")
        if len(cells) > 2 and cells[1].strip() in MODES and cells[1].strip() not in rerun:
            rows[cells[1].strip()] = line
    return rows


if __name__ == "__main__":
    main()
