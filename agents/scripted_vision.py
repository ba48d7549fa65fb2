"""The scripted coder's programs when the observation holds no poses (``vision+masks`` perception).

The prompt then carries no object number, so the program localizes in ``control``: each
step it turns the instance masks and depth into poses and sizes (its learned skill
``skills/scripted_perception.py``), plans each pick-and-place goal from them at its first
call, and runs the same phase machines as under the other modes. A grasp that misses is
printed (``missed <object> at step <n>``); the next replan reads it in "what your program
reported" and retries around the estimate, as under noisy poses. Goals on fixtures
(drawers, doors, knobs, shelves) need handle positions that masks do not give: they are
not attempted. Without masks (``vision``) the scripted coder has no detector and holds.
"""

from __future__ import annotations

import re
from pathlib import Path

from agents.scripted_coder import SEARCH
from tasks import TaskSpec, predicate_name

PERCEPTION_SKILL = "scripted_perception"
PERCEPTION_SKILL_SOURCE = (Path(__file__).with_name("prompts") / "skills" / f"{PERCEPTION_SKILL}.py").read_text()

PROGRAM = '''
GOALS = {goals!r}  # (object, support object or surface region, retry offset along / across the closing line)
NAMES = {names!r}
SEEN, PLAN, STATE = {{}}, [], {{"i": 0}}


def place_of(obs, obj, where):
    """Where the object's centre is let go of: over its support's top, or over a surface region."""
    ext = obs["object_extents"][obj]
    if where in obs["objects"]:
        support, half = obs["objects"][where], obs["object_extents"][where]
        return np.array([support[0], support[1], support[2] + half[2] + ext[2] + 0.015])
    region = obs.get("regions", {{}}).get(where)
    return None if region is None else np.array([region[0], region[1], ext[2] + 0.015])


def plan(obs):
    for obj, where, (along, across) in GOALS:
        place = place_of(obs, obj, where) if obj in obs["objects"] else None
        if place is None:
            print(f"cannot see {{obj}} or {{where}}: not attempted")
            continue
        pos, ext = obs["objects"][obj], obs["object_extents"][obj]
        if np.hypot(*(pos[:2] - place[:2])) < 0.03 and pos[2] < place[2]:
            continue  # already there
        yaw = grasp_yaw(pos[3:], ext, yaw_of(obs["ee_quat"]) - np.pi / 2)
        shift = along * np.array([np.cos(yaw), np.sin(yaw)]) + across * np.array([-np.sin(yaw), np.cos(yaw)])
        carry = max(0.25, place[2] + ext[2] + 0.08)
        PLAN.append(PickPlace(obj, place, carry_height=carry, grasp_offset=[shift[0], shift[1], 0.0],
                              resume=not PLAN))


def control(obs, J):
{rotation}    perceive(obs, SEEN, NAMES)
    if "planned" not in STATE:
        STATE["planned"] = True
        plan(obs)
    return run_plan(PLAN, STATE, obs, J)
'''


def _owner(region: str, objects: dict[str, str]) -> str | None:
    """The object whose region ``region`` is (``basket_1`` of ``basket_1_contain_region``), if any."""
    owners = [name for name in objects if region.startswith(name + "_")]
    return max(owners, key=len) if owners else None


def vision_reply(
    task: TaskSpec, step: int, open_loop: bool, paper: bool, texts: str, has_masks: bool
) -> tuple[str, list[str], dict[str, str]]:
    """``(code, notes, skills it needs)`` of one replan under a vision perception mode.

    ``texts`` is every text of the request (what earlier programs printed is in it).
    """
    if not has_masks:
        code = (
            "import numpy as np\n\n\ndef control(obs, J):\n"
            '    return np.append(obs["arm_ctrl"], 1.0)  # no detector: hold still\n'
        )
        return code, ["vision without masks: the scripted coder has no detector, so it holds still"], {}
    goals, notes, names = [], [], set()
    for predicate in task.goal:
        if predicate[0] not in ("In", "On") or predicate[1] not in task.objects:
            notes.append(f"{predicate_name(predicate)}: needs fixture positions that masks do not give; not attempted")
            continue
        obj, where = predicate[1], predicate[2]
        # an object to put it on or in, else a region: the program finds it in obs["regions"] or skips it
        support = where if where in task.objects else _owner(where, task.objects)
        misses = len(set(re.findall(rf"missed {re.escape(obj)} at step (\d+)", texts)))
        along, across = SEARCH[(misses - 1) % len(SEARCH)] if misses else (0.0, 0.0)
        if misses:
            notes.append(
                f"diagnosis: the program reported {misses} missed grasp(s) of {obj}: the estimate may be "
                f"off, retrying {100 * (along**2 + across**2) ** 0.5:.1f} cm away (search try {misses})"
            )
        goals.append((obj, support or where, (along, across)))
        names.update(n for n in (obj, support) if n)
    motion = "scripted_pick_place" if paper else "pick_place"
    imports = [
        "import numpy as np",
        f"from skills.{motion} import PickPlace, grasp_yaw, yaw_of",
        f"from skills.{PERCEPTION_SKILL} import perceive",
        "from skills.scripted_plan import run_plan",
    ]
    rotation = ""
    if paper:
        imports.append("from skills.scripted_kinematics import rotational_jacobian")
        rotation = '    obs["ee_jacobian_rot"] = rotational_jacobian(obs["arm_qpos"])\n'
    mode = "open loop (one program for the episode)" if open_loop else f"{len(goals)} goal(s) to try"
    header = [
        f"# scripted coder: replan at step {step}, {mode}; poses from masks and depth",
        *(f"# {n}" for n in notes),
    ]
    body = PROGRAM.format(goals=goals, names=sorted(names), rotation=rotation)
    code = "\n".join([*header, *sorted(imports), "", body.strip(), ""])
    return code, notes, {PERCEPTION_SKILL: PERCEPTION_SKILL_SOURCE}
