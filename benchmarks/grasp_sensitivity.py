"""How far off a grasp point may be: the seed ``PickPlace`` with an offset added to it.

    python -m benchmarks.grasp_sensitivity [--seed 0]

For each Object Picks task (its target object into the basket, one seed), the scripted
expert's ``PickPlace`` runs with exact poses and an offset added to its grasp point:
1 and 2 cm along the fingers' travel (the closing direction), 1 and 2 cm across it
(along the finger pads), and 2 cm too high. Each run stops at the first miss. A cell
says what happened to the grasp: ``held`` (lifted and carried), ``miss`` (the fingers
closed on nothing), ``slip`` (grasped, then lost before the release), and ``+`` when the
object also ended in the basket. Written to the grasp section of docs/perception.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import vlcp_gym  # noqa: F401  (first: it picks the headless GL backend)
from benchmarks.report import machine, write_section  # noqa: E402
from skills_lib.skills.pick_place import PickPlace, grasp_yaw, yaw_of  # noqa: E402
from vlcp_gym.objects import get_object  # noqa: E402
from vlcp_gym.task_lookup import task_env_id, tasks_of  # noqa: E402

DOC = Path(__file__).resolve().parents[1] / "docs" / "perception.md"
OFFSETS = {  # name -> (along the travel, across it, up) in m
    "exact": (0.0, 0.0, 0.0),
    "travel 1 cm": (0.01, 0.0, 0.0),
    "travel 2 cm": (0.02, 0.0, 0.0),
    "across 1 cm": (0.0, 0.01, 0.0),
    "across 2 cm": (0.0, 0.02, 0.0),
    "2 cm high": (0.0, 0.0, 0.02),
}
MAX_STEPS = 300


def grasp_once(env, target: str, offset, seed: int) -> str:
    """Run one PickPlace of ``target`` into the basket with ``offset`` (hand frame)."""
    obs, info = env.reset(seed=seed)
    pose, ext = obs["objects"][target], obs["object_extents"][target]
    yaw = grasp_yaw(pose[3:], ext, yaw_of(obs["ee_quat"]) - np.pi / 2)  # as PickPlace will choose it
    travel, across = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    world = np.append(offset[0] * travel + offset[1] * across, offset[2])
    region = obs["regions"]["basket_1_contain_region"]
    place = region[:3] + [0.0, 0.0, ext[2] + 0.02]
    pick = PickPlace(target, place_pos=place, grasp_offset=world)
    u = env.unwrapped
    body = u.scene_state.body_id(target)
    held = False
    for _ in range(MAX_STEPS):
        obs, _, terminated, truncated, info = env.step(pick.step(obs))
        if pick.misses:
            return "slip" if held else "miss"
        held = held or (pick.phase == "carry" and u.scene_state.lifted(body))
        if terminated or truncated or pick.phase == "done":
            break
    result = "held" if held else "miss"
    return result + (" +" if info["success"] else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    rows = []
    for task in tasks_of("ObjectPicks"):
        env = gym.make(task_env_id(task), disable_env_checker=True)
        target = task.goal[0][1]
        ext = get_object(task.objects[target]).half_extents  # what the env's object_extents reports
        cells = [grasp_once(env, target, offset, args.seed) for offset in OFFSETS.values()]
        narrow = 2 * min(ext[0], ext[1]) * 100
        rows.append(f"| {task.objects[target]} | {narrow:.1f} | " + " | ".join(cells) + " |")
        env.close()
    lines = [
        "## Grasp sensitivity (`benchmarks/grasp_sensitivity.py`)",
        "",
        f"Command: `python -m benchmarks.grasp_sensitivity --seed {args.seed}`; {machine()}; "
        f"{time.perf_counter() - start:.0f} s. Exact poses; the offset is added to `PickPlace`'s grasp point in "
        "the hand's frame: *travel* is the direction the fingers close along (they open to 8 cm), *across* is "
        "along the finger pads. `held`: lifted and carried; `miss`: closed on nothing; `slip`: lost after "
        "lifting; `+`: it also ended in the basket. One seed per object.",
        "",
        "| object | narrow side (cm) | " + " | ".join(OFFSETS) + " |",
        "|---|---|" + "---|" * len(OFFSETS),
        *rows,
    ]
    body = "\n".join(lines)
    write_section("grasp_sensitivity", body, doc=DOC, header="# Perception\n")
    print(body)


if __name__ == "__main__":
    main()
