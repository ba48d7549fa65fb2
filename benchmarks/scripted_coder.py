"""Success of the embedded scripted coder (``vlcp/scripted``) per family, beside the expert.

Runs every task of each family (or the 57-task sweep) for the given seeds with the
closed-loop wrapper at ``K`` and writes a Markdown table; results are labelled scripted.

    .venv/bin/python benchmarks/scripted_coder.py --K 50 --seeds 0 --out docs/scripted_coder.md
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def run_task(args: tuple[str, str, list[int], int, float]) -> dict:
    family, task, seeds, K, error_rate = args
    import gymnasium as gym

    import vlcp_gym  # noqa: F401
    from agents import ReplanWrapper, ScriptedExpert, run_policy_episode

    env = gym.make(f"VLCP/{family}-v0", task=task, disable_env_checker=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp, ReplanWrapper(env, "vlcp/scripted", K=K, log_dir=tmp,
                                                             reset_skills=True, error_rate=error_rate) as agent:
        for seed in seeds:
            expert = run_policy_episode(env, ScriptedExpert(env.unwrapped.task), seed).success
            try:
                r = agent.run_episode(seed)
                rows.append({"seed": seed, "success": r.success, "expert": expert, "steps": r.steps,
                             "replans": r.replans, "errors": r.reply_errors + r.runtime_errors, "note": ""})
            except Exception as e:  # noqa: BLE001 - a task the coder cannot plan is a row, not a crash
                rows.append({"seed": seed, "success": False, "expert": expert, "steps": 0, "replans": 0,
                             "errors": 1, "note": f"{type(e).__name__}: {str(e)[:80]}"})
    env.close()
    return {"family": family, "task": task, "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, default=50)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--error-rate", type=float, default=0.0)
    ap.add_argument("--families", nargs="+", default=["ObjectPicks", "Kitchen", "LivingRoom"])
    ap.add_argument("--vlcp57", action="store_true", help="only the 57-task sweep")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    from tasks import all_tasks

    jobs = [(t.family, t.name, a.seeds, a.K, a.error_rate) for t in all_tasks()
            if t.family in a.families and (t.vlcp57 or not a.vlcp57)]
    t0 = time.time()
    with ProcessPoolExecutor(a.workers, mp_context=get_context("spawn")) as pool:
        results = list(pool.map(run_task, jobs))
    lines = [(f"Scripted coder (`vlcp/scripted`, error_rate={a.error_rate}), K={a.K}, seeds {a.seeds}; "
              f"{len(jobs)} tasks, {time.time() - t0:.0f} s on {a.workers} workers. Results are scripted."), "",
             "| family | tasks | episodes | scripted coder success | expert success |", "|---|---|---|---|---|"]
    failures = []
    for family in a.families:
        rows = [(r["task"], row) for r in results if r["family"] == family for row in r["rows"]]
        if not rows:
            continue
        ok = sum(row["success"] for _, row in rows)
        ex = sum(row["expert"] for _, row in rows)
        n_tasks = len({t for t, _ in rows})
        lines.append(f"| {family} | {n_tasks} | {len(rows)} | {ok}/{len(rows)} ({100 * ok / len(rows):.0f}%) | "
                     f"{ex}/{len(rows)} ({100 * ex / len(rows):.0f}%) |")
        failures += [f"- {family} `{t}` seed {row['seed']}: expert {'ok' if row['expert'] else 'fails'}"
                     f"{'; ' + row['note'] if row['note'] else ''}" for t, row in rows if not row["success"]]
    text = "\n".join(lines + (["", "Failed episodes:", *failures] if failures else []))
    print(text)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(f"# Scripted coder success per family\n\n{text}\n\nCommand: `.venv/bin/python "
                         f"benchmarks/scripted_coder.py {' '.join(sys.argv[1:])}`\n")


if __name__ == "__main__":
    main()
