"""Success of the embedded scripted coder (``vlcp/scripted``) per family, beside the expert.

    python -m benchmarks.scripted_coder [--seeds 0 1] [--protocols paper full] [--workers 2]

Runs every task of every family through ``vlcp-bench``'s runner under four conditions per
protocol (error rate 0 and 0.3, K=50 and K=T) and the privileged expert on the same seeds,
then rewrites ``docs/scripted_coder.md``. The sweep folder (``--out``) is resumable.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from tasks import all_tasks
from vlcp_bench.analysis import conditions, success_table
from vlcp_bench.jobs import Condition, condition_options, make_jobs
from vlcp_bench.runner import run_sweep
from vlcp_gym.registration import HORIZON

DOC = Path(__file__).resolve().parents[1] / "docs" / "scripted_coder.md"
CONDITIONS = [(0.0, 50), (0.0, HORIZON), (0.3, 50), (0.3, HORIZON)]
INTRO = """# Scripted coder success per family

The embedded scripted coder (`vlcp/scripted`, see `docs/agents.md`) through the full VLCP loop:
litellm, the prompt, reply parsing, the sandbox and the skill library, on every task of every family
(library reset per episode), under each protocol (`docs/protocols.md`) with privileged perception,
beside the privileged scripted expert on the same seeds. The error model plans a fraction of grasp
attempts wrong (a centimetre short, a lateral offset, or a slipping grip); in closed loop the coder
reads the miss in the next replan's numeric state and corrects it. All numbers here are **scripted**
results, not a language model's.
"""


def _cell(rate: dict) -> str:
    return f"{rate['successes']}/{rate['n']} ({100 * rate['rate']:.0f}%)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--protocols", nargs="+", default=["paper", "full"], choices=["paper", "full"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/scripted_coder"))
    args = parser.parse_args()
    tasks = list(all_tasks())
    seed, episodes = min(args.seeds), max(args.seeds) - min(args.seeds) + 1
    start = time.perf_counter()
    expert = Condition("expert", HORIZON)
    store = run_sweep(make_jobs(tasks, [expert], episodes, seed), args.out, workers=args.workers)
    coder = {
        (protocol, rate, k): Condition(
            "vlcp/scripted", k, protocol=protocol, options=condition_options({"error_rate": rate})
        )
        for protocol in args.protocols
        for rate, k in CONDITIONS
    }
    for (_, rate, _), condition in coder.items():
        store = run_sweep(
            make_jobs(tasks, [condition], episodes, seed),
            args.out,
            workers=args.workers,
            llm_kwargs={"error_rate": rate},
        )
    wall = time.perf_counter() - start
    grouped = conditions(store.rows())
    expert_rates = success_table(grouped[expert.key])
    header = ["| condition | " + " | ".join(f for f in expert_rates if f != "pooled") + " | pooled |"]
    lines = [
        INTRO,
        f"Command: `python -m benchmarks.scripted_coder --seeds {' '.join(map(str, args.seeds))}`; "
        f"{len(tasks)} tasks x {episodes} seeds per condition; {wall:.0f} s on "
        f"{args.workers} workers (less when the sweep folder already holds finished episodes).",
        "",
        *header,
        "|---" * (len(expert_rates) + 1) + "|",
    ]
    rows = [("expert (privileged)", expert_rates)]
    for (protocol, rate, k), condition in coder.items():
        loop = "K=T (open loop)" if k >= HORIZON else f"K={k}"
        label = f"scripted coder, `{protocol}`, error rate {rate}, {loop}"
        rows.append((label, success_table(grouped[condition.key])))
    for label, table in rows:
        lines.append(f"| {label} | " + " | ".join(_cell(table[f]) for f in expert_rates) + " |")
    clean = [c for (_, rate, k), c in coder.items() if rate == 0.0 and k < HORIZON]
    failed: dict[tuple[str, str], list[str]] = {}
    for condition in clean:  # where the coder falls short with no error injected, in closed loop
        for r in grouped[condition.key]:
            if not r["success"]:
                failed.setdefault((r["family"], r["task"]), []).append(f"{condition.protocol} seed {r['seed']}")
    if failed:
        lines += ["", "Failed episodes at error rate 0, K=50:"]
        lines += [f"- {fam} `{task}`: {', '.join(where)}" for (fam, task), where in sorted(failed.items())]
    DOC.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
