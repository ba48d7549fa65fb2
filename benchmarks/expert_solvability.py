"""Proof that every task is solvable: the scripted expert on 10 seeds per task.

    python -m benchmarks.expert_solvability [--family Study] [--seeds 10] [--workers 2]
                                            [--task ALIAS_OR_NAME ...] [--no-write]

Families default to all seven (``tasks.FAMILIES``). Writes one section per family to
``docs/tasks.md`` (other families' sections are kept, so each family's script run appends
or refreshes its own table); a failed seed is listed with the goal predicates that did
not hold at the end, and a family's known failures are explained under its table
(``NOTES``). Exits with status 1 when a task is solved in fewer than ``--min-success`` of
its seeds.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "tasks.md"
HEADER = (
    "# Tasks\n\nEvery task of the suite and how often the scripted expert (`agents/expert.py`) solves it "
    "from the privileged observation (exact poses and the fixtures' geometry that the `privileged` and `noisy` "
    "observations hold; `agents/expert.py` says what it reads). Each family's section is written by "
    "`python -m benchmarks.expert_solvability --family <family>`. The scenes at reset are in "
    "`docs/scenes.png` (`python scripts/contact_sheet.py`).\n"
)


def run_task(args: tuple[str, str, int]) -> dict:
    """Episodes of one task: ``{name, scene, vlcp57, successes, steps, misses, seconds}``."""
    family, name, seeds = args
    import gymnasium as gym

    from agents import ScriptedExpert, run_policy_episode
    from vlcp_gym import unwrap  # (first: registers the ids, picks the GL backend)

    env = gym.make(f"VLCP/{family}-v0", task=name)
    task = unwrap(env).task
    start = time.perf_counter()
    results, unmet = [], {}
    for seed in range(seeds):
        expert = ScriptedExpert(task)
        result = run_policy_episode(env, expert, seed)
        results.append((result.success, result.steps, expert.misses))
        if not result.success:
            unmet[seed] = [name for name, ok in result.info["predicates"].items() if not ok]
    env.close()
    solved = [steps for ok, steps, _ in results if ok]
    return {
        "name": task.name,
        "alias": task.alias,
        "scene": task.scene,
        "vlcp57": task.vlcp57,
        "successes": len(solved),
        "seeds": seeds,
        "failed_seeds": [s for s, r in enumerate(results) if not r[0]],
        "unmet": unmet,
        "mean_steps": sum(solved) / len(solved) if solved else float("nan"),
        "misses": sum(r[2] for r in results),
        "seconds": time.perf_counter() - start,
    }


def table(rows: list[dict], family: str, machine: str) -> str:
    total = sum(r["successes"] for r in rows)
    runs = sum(r["seeds"] for r in rows)
    lines = [
        f"## {family}",
        "",
        f"`python -m benchmarks.expert_solvability --family {family}` on {machine}: "
        f"{total}/{runs} episodes solved ({len(rows)} tasks, seeds 0..{rows[0]['seeds'] - 1}).",
        "",
        "| task | scene | vlcp57 | solved | mean steps | grasp misses | failed seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = r["alias"] if r["alias"] != r["name"] else r["name"]
        lines.append(
            f"| `{name}` | {r['scene']} | {'yes' if r['vlcp57'] else 'no'} | {r['successes']}/{r['seeds']} | "
            f"{r['mean_steps']:.0f} | {r['misses']} | {_failed(r)} |"
        )
    if family in NOTES:
        lines += ["", NOTES[family]]
    return "\n".join(lines)


def _failed(row: dict) -> str:
    """``4, 7`` or, where the goal predicates that failed are known, ``4, 7 (unmet: Close(x))``."""
    if not row["failed_seeds"]:
        return "-"
    seeds = ", ".join(map(str, row["failed_seeds"]))
    unmet = sorted({name for names in row.get("unmet", {}).values() for name in names})
    return f"{seeds} (unmet: {'; '.join(f'`{u}`' for u in unmet)})" if unmet else seeds


NOTES = {
    "Study": (
        "The shelf's layers are closed above (26 cm clear): an upright hand that carries a book (10.5 x 6.6 cm) in "
        "by its middle meets the board over the layer with its wrist (link 6, 0.22 m over the fingertips) before "
        "the book's middle is past the opening. The expert then holds the book with the hand leant 0.5 rad "
        "(`PickPlace(tilt=...)`, `expert_articulated.lean_way_in`): the fingertips lead the way in, the wrist "
        "trails out in front of the board, and the book's middle goes 5 cm past the opening."
    ),
    "Long": (
        "The microwave task's failed seeds (1 and 4): the mug is in, but the arm ends its insertion wound up (the "
        "base joint turned about 2 rad, joints 3 and 7 at their limits), and on the way to the open door's handle, "
        "beside the robot's base, the base joint runs into its limit: the hand never reaches the handle. Taking the "
        "joints back to their pose at reset first was tried: the hand then takes the handle, but closing the door "
        "(pushed fully open, 1.9 rad, by the arm on the way in) no longer fits in the 500 steps."
    ),
    "Kitchen": (
        "`kitchen10_put_butter_back_top_drawer_cabinet_close`'s failed seed: the arm comes down against the open top "
        "drawer, which stands out beside the butter, and the hand stops about 10 cm over it three times; the fourth "
        "grasp takes it too late to put it in and close the drawer."
    ),
    "Goal": (
        "`turn_stove`'s failed seed: on its way down to the knob the arm knocks over the wine bottle standing in "
        "front of the stove, which then lies against the knob."
    ),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", action="append", help="family to run (repeatable; default: every family)")
    parser.add_argument("--task", action="append", help="only these tasks (alias or LIBERO name); implies --no-write")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--min-success", type=int, default=8)
    parser.add_argument("--no-write", action="store_true", help="print the tables, leave docs/tasks.md alone")
    args = parser.parse_args()

    from benchmarks.report import machine, write_section
    from tasks import FAMILIES
    from vlcp_gym.task_lookup import resolve_task, tasks_of

    families = args.family or list(FAMILIES)
    failed = False
    ctx = mp.get_context("spawn")  # fork after a GL context hangs
    with ctx.Pool(args.workers) as pool:
        for family in families:
            tasks = tasks_of(family)
            if args.task:
                tasks = tuple(resolve_task(t, family) for t in args.task if _in_family(t, family))
            if not tasks:
                continue
            rows = pool.map(run_task, [(family, t.name, args.seeds) for t in tasks])
            for r in rows:
                print(
                    f"{r['successes']:2d}/{r['seeds']}  {r['mean_steps']:5.0f} steps  {r['seconds']:5.1f} s  "
                    f"failed {r['failed_seeds']}  {r['alias']}",
                    flush=True,
                )
                failed |= r["successes"] < args.min_success
            body = table(rows, family, machine())
            if args.task or args.no_write:
                print(body)
            else:
                write_section(f"tasks_{family}", body, doc=DOC, header=HEADER)
                print(f"wrote the {family} section of {DOC}")
    return 1 if failed else 0


def _in_family(task: str, family: str) -> bool:
    from vlcp_gym.task_lookup import UnknownTaskError, resolve_task

    try:
        resolve_task(task, family)
        return True
    except UnknownTaskError:
        return False


if __name__ == "__main__":
    sys.exit(main())
