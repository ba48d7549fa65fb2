"""The scripted coder's programs when the observation holds no poses (``vision+masks`` perception).

The prompt then carries no object number, so the program localizes in ``control``: each
step it turns the instance masks and depth into poses and sizes (its learned skill
``skills/scripted_perception.py``) and the handle masks into the handle sites and joint
positions of the fixture parts it moves (``skills/scripted_handles.py``), plans each goal
from them at its first call (a pick-and-place onto an object, a fixture's top or a table
region; a drawer, door or knob move), and runs the same phase machines as under the other
modes. A grasp that misses is printed (``missed <name> at step <n>``), a finished move too
(``done <name> at step <n>``); the next replan reads them in "what your program reported"
and retries around the estimate, as under noisy poses, or drops the finished part (a drawer: it checks
by sight, and pushes a high drawer shut twice); a part move also prints its start (``moving <part> ...``),
so the next program knows how far a knob had turned. Goals
into a fixture's inside (a drawer, a shelf layer) and onto the wine rack are not attempted; a goal onto
a region of the scene's surface (``kitchen_table_plate_right_region``) is placed from ``obs["regions"]``.
Without masks (``vision``) the scripted coder has no detector and holds. docs/perception.md
says how each estimate is made.
"""

from __future__ import annotations

import re
from collections.abc import Collection
from pathlib import Path

from agents.expert_articulated import ARTICULATED_HEADS, OPEN_TO, PUSH_PAST
from agents.scripted_coder import SEARCH
from tasks import TaskSpec, predicate_name
from vlcp_gym import moving_parts, suite_facts
from vlcp_gym.errors import UnknownPartError

PERCEPTION_SKILL = "scripted_perception"
PERCEPTION_SKILL_SOURCE = (Path(__file__).with_name("prompts") / "skills" / f"{PERCEPTION_SKILL}.py").read_text()
HANDLES_SKILL = "scripted_handles"
HANDLES_SKILL_SOURCE = (Path(__file__).with_name("prompts") / "skills" / f"{HANDLES_SKILL}.py").read_text()
ASSUMED_OPEN = {"drawer": 0.2, "door": 1.4, "knob": 1.0}
"""Joint position (m, rad) a part to close is taken at when the masks cannot tell (a knob's grip too small
to give its angle; a drawer with no other drawer to compare with): well open, the joint's stop holds the rest."""
HANDLE_SEARCH = ((0.015, 0.0), (0.0, 0.025), (0.0, -0.025), (-0.015, 0.0), (0.03, 0.0), (0.015, 0.025))
"""Offsets (m, out along the handle and across it) of successive handle retries: a handle's mask centre
lies inward of its grasp point (the fin's middle), so out first."""

PROGRAM = '''
GOALS = {goals!r}  # ("move", object, support / fixture / region, what it is, retry offset along / across the
# closing line) or ("part", fixture part, fixture, kind, joint goal, retry offset out along / across the handle,
# times reported done: check by sight)
NAMES = {names!r}
PARTS = {parts!r}  # (fixture part, its fixture, kind, joint position taken when the masks cannot tell)
HELD = {held!r}  # parts whose handle the hand may hold now (the last program reported no miss of them)
LETTING_GO = ("release", "retreat", "done")
HIGH = 0.2
STEPS_PER_UNIT = {{"drawer": 250.0, "door": 90.0, "knob": 35.0}}
SEEN, HANDLES, PLAN, STATE, DONE, MOVING = {{}}, {{}}, [], {{"i": 0}}, set(), set()


def place_of(obs, obj, where, kind):
    """Where the object's centre is let go of: over its support's top (an object, or a fixture's top:
    toward the robot on a cabinet's top, whose far side is out of reach), or over a surface region."""
    ext = obs["object_extents"][obj]
    if kind == "region":
        region = obs.get("regions", {{}}).get(where)
        return None if region is None else np.array([region[0], region[1], ext[2] + 0.015])
    if where not in obs["objects"]:
        return None
    support, half = obs["objects"][where], obs["object_extents"][where]
    place = np.array([support[0], support[1], support[2] + half[2] + ext[2] + 0.015])
    if kind == "fixture top":
        toward = obs["ee_pos"][:2] - place[:2]
        room = 0.5 * max(0.0, min(half[0], half[1]) - max(ext[0], ext[1]))  # halfway to the edge: the estimate is rough
        place[:2] += toward / max(np.linalg.norm(toward), 1e-9) * room
    return place


def part_move(obs, part, fixture, kind, goal, shift, recheck):
    """The HandleMove that takes ``part`` to joint position ``goal``, from the estimated handle and joint.
    ``recheck``: how many times earlier programs reported the move done; redo a done one only when a drawer
    is seen still open (closed) by more than ``RECHECK`` (m)."""
    sites = obs["fixture_sites"]
    if f"{{part}}_handle" not in sites:
        print(f"cannot see the {{part}} handle: not attempted")
        return None
    q = float(obs["fixtures"][part][0])
    delta = goal - q
    # a drawer pushed shut may stall a centimetre or two out, closer than the masks tell: one high enough for
    # the arm to push again (over HIGH m; at a low one a long push winds the arm to its limits) is pushed twice
    twice = kind == "drawer" and delta < 0 and float(sites[f"{{part}}_handle"][2]) > HIGH
    recheck = recheck >= (2 if twice else 1)
    if recheck and (kind != "drawer" or (delta < 0 and q < RECHECK) or (delta > 0 and q > OPEN_AT - RECHECK)):
        return None
    if recheck:
        print(f"{{part}} reported done but seen at {{q:.3f}}: redoing it")
    least = 15
    if kind == "drawer" and delta < 0:  # the estimate may read short: push further and longer (a short push
        delta, least = delta - RECHECK, 40 if twice else 15  # stalls a drawer near its stop; a low one's long
        # push winds the arm to its limits), the drawer's stop holds it
    turn = {{"drawer": 0.0, "knob": delta}}.get(kind)
    if turn is None:  # a door: the hand turns with it
        turn = opening_sign(obs, part) * delta
    handle = sites[f"{{part}}_handle"]
    out = (sites[f"{{part}}_handle_end"] - handle)[:2]
    out = out / max(np.linalg.norm(out), 1e-9)
    offset = shift[0] * out + shift[1] * np.array([-out[1], out[0]])
    top = fixture_top(HANDLES, part)
    clear = max(float(handle[2]), -1.0 if top is None else float(top[2])) + 0.06
    return HandleMove(part, steps=max(least, int(abs(delta) * STEPS_PER_UNIT[kind])), path_spec=(kind, goal),
                      clear_z=clear, turn=turn, grasp_offset=[offset[0], offset[1], 0.0], resume=not PLAN)


def at_handle(obs, part):
    """Whether the hand is at the estimated handle of ``part`` (within 6 cm)."""
    handle = obs["fixture_sites"].get(f"{{part}}_handle")
    return handle is not None and float(np.linalg.norm(obs["ee_pos"] - handle)) < 0.06


def plan(obs):
    for goal in GOALS:
        if goal[0] == "part":
            move = part_move(obs, *goal[1:])
            if move is not None:
                PLAN.append(move)
            elif goal[6] and not PLAN and float(obs["gripper_ctrl"][0]) < 0.5 and at_handle(obs, goal[1]):
                PLAN.append(LetGo())  # reported done and seen there: the hand still holds its handle
            continue
        _, obj, where, kind, (along, across) = goal
        place = place_of(obs, obj, where, kind) if obj in obs["objects"] else None
        if place is None:
            print(f"cannot see {{obj}} or {{where}}: not attempted")
            continue
        pos, ext = obs["objects"][obj], obs["object_extents"][obj]
        if np.hypot(*(pos[:2] - place[:2])) < 0.03 and pos[2] < place[2]:
            continue  # already there
        yaw, pan = None, handled_body(obs, obj)
        if pan is not None:  # a round body with a long handle: by the rim beside the handle (it hangs stiffly)
            body, out, radius = pan
            perp = np.array([-out[1], out[0]])
            away = obs["ee_pos"][:2] - pos[:2] if kind in ("object", "region") else pos[:2] - place[:2]
            side = 1.0 if perp @ away >= 0 else -1.0
            point = body + PAN_TOWARD_HANDLE * out + side * (radius + 0.002) * perp
            offset = np.array([point[0] - pos[0], point[1] - pos[1], ext[2] - 0.0115])
            yaw = closing = float(np.arctan2(perp[1], perp[0]))
        elif 2 * min(ext[0], ext[1]) > WIDE:  # wider than the open fingers: take it by the rim
            depth = max(0.005, min(0.015, 2 * ext[2] - 0.011))  # a low rim (a plate's) is taken just under its top
            offset, yaw = rim_grasp(pos[:3], ext, toward=obs["ee_pos"], depth=depth)
            closing = yaw
        else:
            offset, closing = np.zeros(3), grasp_yaw(pos[3:], ext, yaw_of(obs["ee_quat"]) - np.pi / 2)
        c, s = np.cos(closing), np.sin(closing)
        shift = along * np.array([c, s]) + across * np.array([-s, c])
        tops = [obs["objects"][n][2] + obs["object_extents"][n][2] for n in obs["objects"] if n != obj]
        carry = max(0.25, place[2] + ext[2] + 0.08, max(tops, default=0.0) + 2 * ext[2] + 0.06)
        PLAN.append(PickPlace(obj, place, carry_height=carry, grasp_offset=[offset[0] + shift[0], offset[1] + shift[1],
                              offset[2]], yaw=yaw, resume=not PLAN))


def control(obs, J):
{rotation}    perceive(obs, SEEN, NAMES)
    perceive_parts(obs, HANDLES, PARTS, HELD)
    if "planned" not in STATE:
        STATE["planned"] = True
        plan(obs)
    action = run_plan(PLAN, STATE, obs, J)
    for k, machine in enumerate(PLAN):
        if getattr(machine, "part", None) and machine.phase == "move" and k not in MOVING:  # the next replan
            MOVING.add(k)  # reads it: how far the part has come by then, where the masks cannot tell
            print(f"moving {{machine.part}} from {{float(obs['fixtures'][machine.part][0]):.3f}} to "
                  f"{{machine.path_spec[1]:.3f}} over {{machine.steps}} steps at step {{obs['step']}}")
        finished = machine.phase == "done"
        if getattr(machine, "part", None):  # a part: once its path has run (the hand then settles and lets go)
            finished = machine.phase in LETTING_GO or machine.phase == "move" and machine._s >= 1.0
        if finished and k not in DONE:
            # the next replan reads it: that goal is not redone (a part is done once the hand lets go of it)
            DONE.add(k)
            print(f"done {{getattr(machine, 'part', getattr(machine, 'obj', '?'))}} at step {{obs['step']}}")
    return action
'''
WIDE = 0.09
"""Objects whose estimated narrow side is wider than this (m) are taken by the rim (a bowl; the expert takes
any wider than 7 cm so, and the estimate of a 6.8 cm can may read 10% wide)."""
RECHECK = 0.03
"""A drawer reported done is redone when seen this far (m) short of its goal (the estimate's error is 1 to
2 cm); a drawer being closed is pushed this much past its estimated position."""
DRAWER_OPEN_AT = next(t.open_at for t in suite_facts().part_thresholds if t.kind == "drawer")
"""How far out (m) a drawer counts as open (the suite's public facts, as the prompt states them)."""
PAN_TOWARD_HANDLE = 0.02
"""How far (m) from a handled body's centre toward its handle the fingers take its side rim (where the
expert takes a pan: the pan hangs stiffly from there)."""
FIXTURE_TOPS = {"top_side", "cook_region"}
"""Region keys of fixtures that lie on the fixture's top: the fixture's mask gives that top."""


def _fixture_top(predicate: tuple[str, ...], fixtures: dict[str, str]) -> str | None:
    """The fixture instance whose top ``predicate`` puts something on (``On(obj, <fixture>_top_side)``), if any."""
    if predicate[0] != "On" or len(predicate) < 3:
        return None
    owner = _owner(predicate[2], fixtures)
    return owner if owner and predicate[2].removeprefix(owner + "_") in FIXTURE_TOPS else None


def _surface_region(regions: Collection[str], region: str) -> bool:
    """Whether ``region`` is one of the surface regions that the prompt's state lists
    (``kitchen_table_plate_right_region``): the observation gives those under every mode, so the
    program finds it in ``obs["regions"]``."""
    return region in regions


def _owner(region: str, objects: dict[str, str]) -> str | None:
    """The object whose region ``region`` is (``basket_1`` of ``basket_1_contain_region``), if any."""
    owners = [name for name in objects if region.startswith(name + "_")]
    return max(owners, key=len) if owners else None


def vision_reply(
    task: TaskSpec,
    step: int,
    open_loop: bool,
    paper: bool,
    texts: str,
    has_masks: bool,
    live: str = "",
    regions: Collection[str] = (),
) -> tuple[str, list[str], dict[str, str]]:
    """``(code, notes, skills it needs)`` of one replan under a vision perception mode.

    ``texts`` is every text of the request (what earlier programs printed is in it), ``live`` the text of
    its live turn (what the last program printed), ``regions`` the region names of its state.
    """
    if not has_masks:
        code = (
            "import numpy as np\n\n\ndef control(obs, J):\n"
            '    return np.append(obs["arm_ctrl"], 1.0)  # no detector: hold still\n'
        )
        return code, ["vision without masks: the scripted coder has no detector, so it holds still"], {}
    goals: list[tuple] = []
    notes: list[str] = []
    names: set[str] = set()
    parts: list[tuple] = []
    for predicate in task.goal:
        if predicate[0] in ARTICULATED_HEADS:
            goals += _part_goals(task, predicate, texts, notes, parts, step)
            continue
        top = _fixture_top(predicate, task.fixtures)
        surface = len(predicate) >= 3 and _surface_region(regions, predicate[2])
        if (
            predicate[0] not in ("In", "On")
            or predicate[1] not in task.objects
            or (top is None and not surface and _owner(predicate[2], task.fixtures))
        ):
            notes.append(
                f"{predicate_name(predicate)}: needs a region inside a fixture, which masks do not give; not attempted"
            )
            continue
        obj, where = predicate[1], predicate[2]
        # an object to put it on or in, a fixture's top, else a region: the program finds it in obs["regions"]
        support = top or (where if where in task.objects else None if surface else _owner(where, task.objects))
        kind = "fixture top" if top else "object" if support else "region"
        misses = len(set(re.findall(rf"missed {re.escape(obj)} at step (\d+)", texts)))
        along, across = SEARCH[(misses - 1) % len(SEARCH)] if misses else (0.0, 0.0)
        if misses:
            notes.append(
                f"diagnosis: the program reported {misses} missed grasp(s) of {obj}: the estimate may be "
                f"off, retrying {100 * (along**2 + across**2) ** 0.5:.1f} cm away (search try {misses})"
            )
        goals.append(("move", obj, support or where, kind, (along, across)))
        names.update(n for n in (obj, support) if n)
    motion = "scripted_pick_place" if paper else "pick_place"
    articulated = "scripted_articulated" if paper else "articulated"
    imports = [
        "import numpy as np",
        f"from skills.{motion} import PickPlace, grasp_yaw, rim_grasp, yaw_of",
        f"from skills.{PERCEPTION_SKILL} import handled_body, perceive",
        f"from skills.{HANDLES_SKILL} import fixture_top, perceive_parts",
        f"from skills.{articulated} import HandleMove, opening_sign",
        "from skills.scripted_plan import LetGo, run_plan",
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
    held = sorted(p[0] for p in parts if f"missed {p[0]} at step" not in live)
    body = PROGRAM.format(goals=goals, names=sorted(names), parts=parts, held=held, rotation=rotation)
    body = (
        body.replace("WIDE", repr(WIDE))
        .replace("RECHECK", repr(RECHECK))
        .replace("OPEN_AT", repr(DRAWER_OPEN_AT))
        .replace("PAN_TOWARD_HANDLE", repr(PAN_TOWARD_HANDLE))
    )
    code = "\n".join([*header, *sorted(imports), "", body.strip(), ""])
    return code, notes, {PERCEPTION_SKILL: PERCEPTION_SKILL_SOURCE, HANDLES_SKILL: HANDLES_SKILL_SOURCE}


def _part_goals(
    task: TaskSpec, predicate: tuple[str, ...], texts: str, notes: list[str], parts: list[tuple], step: int
) -> list:
    """The program's ``("part", ...)`` goals for a joint goal (``Open``, ``Close``, ``Turnon``...), and
    its parts appended to ``parts``; a part that an earlier program reported done is left out."""
    opening = predicate[0] in ("Open", "Turnon", "TurnOn")
    try:
        found = moving_parts(task.fixtures, predicate[1])  # names and kinds: vision obs hold no fixture_parts
    except UnknownPartError:
        notes.append(f"{predicate_name(predicate)}: no fixture part to move; not attempted")
        return []
    out = []
    for part in found[:1] if opening else found:
        joint, fixture = part.joint, part.fixture
        assumed = _moved_to(joint, texts, step)
        if assumed is None:
            assumed = 0.0 if opening else ASSUMED_OPEN[part.kind]
        parts.append((joint, fixture, part.kind, assumed))
        done = len(re.findall(rf"done {re.escape(joint)} at step", texts))  # times reported done
        if done:  # the program checks a drawer by sight and redoes it if it is not there; lets go of the rest
            notes.append(f"{predicate_name(predicate)}: the program reported the {joint} move done")
        misses = len(set(re.findall(rf"missed {re.escape(joint)} at step (\d+)", texts)))
        shift = HANDLE_SEARCH[(misses - 1) % len(HANDLE_SEARCH)] if misses else (0.0, 0.0)
        if misses:
            notes.append(
                f"diagnosis: the program reported {misses} missed grasp(s) of the {joint} handle: the estimate "
                f"may be off, retrying {100 * shift[0]:+.1f} cm out along it, {100 * shift[1]:+.1f} cm across "
                f"(search try {misses})"
            )
        goal = OPEN_TO[part.kind] if opening else -PUSH_PAST[part.kind]
        out.append(("part", joint, fixture, part.kind, goal, shift, done))
    return out


def _moved_to(part: str, texts: str, step: int) -> float | None:
    """Where ``part`` is by ``step``, from the last move of it that a program reported starting
    (``moving <part> from <q0> to <q1> over <n> steps at step <s>``): ``q0`` plus the share of the way its
    ``n`` steps had run; None if none was reported. It stands in where the masks cannot tell (a knob)."""
    moves = re.findall(rf"moving {re.escape(part)} from (\S+) to (\S+) over (\d+) steps at step (\d+)", texts)
    if not moves:
        return None
    try:  # what a program printed: untrusted text, which need not parse
        q0, q1, steps, start = (float(v) for v in moves[-1])
    except ValueError:
        return None
    return q0 + (q1 - q0) * min(1.0, max(0.0, (step - start) / max(steps, 1.0)))
