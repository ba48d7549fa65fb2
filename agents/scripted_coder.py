"""The scripted coder behind ``model="vlcp/scripted"``: writes control code from the messages.

It reads only what a real model gets: the task id in Block C (the goal predicates come
from the task's public definition in ``tasks``), the learned skills in Block B, and the
live turn's numeric state, previous code and errors. It plans each goal with the
scripted expert's planner on a pseudo-observation rebuilt from that JSON, and writes a
program that constructs the same seed-skill phase machines (``skills.pick_place``...):
there is no second copy of motion code. At its first replan it writes the skill
``skills/scripted_plan.py`` (a plan runner) that every later program imports.

Its error model (:mod:`agents.scripted_errors`, ``error_rate`` per new grasp attempt) plans
some grasps wrong as the paper's failures look: short, lateral, or a slipping grip. What it
reads from a request is :mod:`agents.scripted_reading`.

When a later replan shows a miss in the numeric state (hand at the object, gripper
closed on nothing, object still down) it diagnoses it, names it in a code comment and
retries without the error. In open loop (one request for the whole horizon) it writes
one program from its first reading, as Code-as-Policies would.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from agents.codegen import constructor_source
from agents.scripted_errors import ErrorModel
from agents.scripted_reading import (
    Reading,
    holding,
    message_text,
    near_handle,
    previous_float,
    previous_list,
    pseudo_obs,
    quat_matrix,
    read_messages,
)
from agents.trace import FAILED_GRASP_DISTANCE
from skills_lib.skills.gripper import EMPTY_OPENING
from skills_lib.skills.pick_place import FREE_OPENING, grasp_yaw, yaw_of
from tasks import predicate_name

PLAN_SKILL = "scripted_plan"
SKILLS_DIR = Path(__file__).with_name("prompts") / "skills"
PLAN_SKILL_SOURCE = (SKILLS_DIR / f"{PLAN_SKILL}.py").read_text()
"""The learned skill the scripted coder writes at its first replan (a plan runner and ``LetGo``)."""
OWN_MOTION = ("gripper", "motion", "pick_place", "articulated", "push")
"""Under the paper protocol these seed modules are not importable: the scripted coder writes
its own copies as learned skills ``scripted_<name>`` at its first replan."""
KINEMATICS_SKILL = "scripted_kinematics"
_RELATIVE_IMPORT = re.compile(r"^from \.(" + "|".join(OWN_MOTION) + r") import", re.MULTILINE)
_SEED_IMPORT = re.compile(r"\bfrom skills\.(" + "|".join(OWN_MOTION) + r") import")


def own_skills() -> dict[str, str]:
    """The learned skills the scripted coder writes under the paper protocol: its own motion
    machinery (the seed phase machines, renamed), a plan runner and the rotational Jacobian."""
    from skills_lib import SEED_SKILLS_DIR

    sources = {f"scripted_{m}": (SEED_SKILLS_DIR / f"{m}.py").read_text() for m in OWN_MOTION}
    sources[PLAN_SKILL] = PLAN_SKILL_SOURCE
    sources[KINEMATICS_SKILL] = (SKILLS_DIR / f"{KINEMATICS_SKILL}.py").read_text()
    return {name: _RELATIVE_IMPORT.sub(r"from .scripted_\1 import", src) for name, src in sources.items()}


FINGER_PAD_DEPTH = 0.03
"""How far below the tool centre the closing fingers still catch an object's top (m, measured)."""
SHORT_GAP = 0.01
"""``short``: the pads close this far above the object's top (m)."""
SLIP_LOOSEN = 0.006
"""``slip``: while lifting, the fingers open to the object's width plus this (m): it slips out."""
SEARCH = ((0.012, 0.0), (-0.012, 0.0), (0.024, 0.0), (-0.024, 0.0), (0.0, 0.012), (0.0, -0.012))
"""Offsets (m, along and across the fingers' closing line) of successive grasp retries when the
perception may be wrong: the grasp is least forgiving along the closing line (docs/perception.md)."""
HANDLE_SEARCH = {
    "on_fixture": ((0.02, 0.0), (0.035, 0.0), (0.02, 0.025), (0.02, -0.025), (0.05, 0.0), (0.035, 0.025)),
    "on_handle": ((0.0, 0.03), (0.0, -0.03), (0.0, 0.045), (0.0, -0.045), (0.02, 0.03), (0.02, -0.03)),
    "empty": ((-0.02, 0.0), (0.0, 0.02), (0.0, -0.02), (-0.035, 0.0), (0.015, 0.0), (-0.02, 0.02)),
}
"""Offsets (m, out along the handle and along the fingers' closing line) of successive handle retries
under imperfect perception. A descent that stopped well above the handle came down on the fixture:
the handle stands out of its front, so the retry goes further out. One that stopped just above it has
a fingertip on the handle: the retry goes sideways along the closing line. Fingers that closed on
nothing at the handle's height passed its end or its side: the retry goes in, then sideways."""
ON_HANDLE_STALL = 0.06
"""A descent stopped less than this (m) over the handle has a fingertip on the handle."""
ON_XY = 0.03
"""``On(a, b)`` with ``b`` an object: their centres are less than this apart (m, Block A)."""


def _search_shift(reading: Reading, name: str, closing_yaw: float) -> tuple[np.ndarray, int]:
    """The next retry's offset (2,) around a pose that may be off, along and across the fingers' closing
    line at ``closing_yaw``, and how many retries of ``name`` the earlier replies made."""
    tries = sum(
        line.startswith("# diagnosis:") and name in line for reply in reading.replies for line in reply.splitlines()
    )
    along, across = SEARCH[tries % len(SEARCH)]
    c, s = np.cos(closing_yaw), np.sin(closing_yaw)
    return along * np.array([c, s]) + across * np.array([-s, c]), tries


def _looks_placed(expert: Any, predicate: tuple[str, ...], state: dict[str, Any], obs: dict[str, Any]) -> bool:
    """A pick-and-place goal that looks reached in the state, let go of (the paper protocol shows no
    per-predicate status): the object's centre inside the goal region's box (Block A's meaning of
    ``In`` and ``On``), or resting on the goal object within ``ON_XY`` of its centre."""
    obj = state["objects"].get(predicate[1]) if len(predicate) > 2 else None
    if obj is None or holding(state, obj):
        return False
    where, pos = predicate[2], np.asarray(obj["pos"], dtype=float)
    region = state.get("regions", {}).get(where)
    if region is not None:
        local = quat_matrix(region["quat_wxyz"]).T @ (pos - region["centre"])
        half = np.asarray(region["half_size"], dtype=float)
        flat = half[2] <= 1e-6  # a scene region is a footprint on the work surface
        inside = np.abs(local[:2]) <= half[:2]
        return bool(inside.all() and (obj["bottom_z"] < 0.01 if flat else abs(local[2]) <= half[2]))
    support = state["objects"].get(where)
    if support is not None:
        return bool(pos[2] > support["pos"][2] and np.hypot(*(pos[:2] - support["pos"][:2])) < ON_XY)
    return False


class ScriptedCoder:
    """Writes the reply text of one replan from its messages (see the module docstring)."""

    def __init__(self, errors: ErrorModel | None = None, recover: bool = True):
        self.errors = errors or ErrorModel()
        self.recover = recover

    def reply(self, messages: list[dict]) -> str:
        reading = read_messages(messages)
        if reading.perception in ("vision", "vision+masks"):
            return self._vision_reply(reading, messages)
        self._grip: dict[int, float] = {}  # id(machine) -> the loosened grip of its slip (that machine's lift only)
        plan_machines: list[Any] = []  # the machines of PLAN, in order (None: LetGo)
        from agents.expert import (
            ScriptedExpert,  # the planner; imported late (it pulls in tasks data)
        )

        obs = pseudo_obs(reading.state)
        expert = ScriptedExpert(reading.task)
        expert.reset(obs, {})
        paper = reading.protocol == "paper"
        if "goal_predicates" in reading.state:
            done = reading.state["goal_predicates"]
        else:  # the paper protocol shows one success flag: judge each goal from the poses
            done = {predicate_name(p): _looks_placed(expert, p, reading.state, obs) for p in expert.goals}
        open_loop = reading.step == 0 and reading.steps_requested >= reading.horizon
        remaining = [p for p in expert.goals if open_loop or not done.get(predicate_name(p), False)]
        notes: list[str] = []
        lines: list[str] = []
        imports = {"from skills.scripted_plan import run_plan"}
        first_machine: Any = None
        for predicate in remaining:
            machine = expert.subtask(predicate, obs)
            if getattr(machine, "phase", None) == "done":  # the planner found nothing to do
                continue
            first = not lines
            note = self._adjust(machine, reading, obs, first=first)
            if note:
                notes.append(note)
            # the first machine picks up where the state shows the move (its resume entry point)
            imps, expr = constructor_source(machine, **({"resume": True} if first else {}))
            imports.update(imps)
            lines.append(f"    {expr},  # {predicate_name(predicate)}")
            plan_machines.append(machine)
            if first:
                first_machine = machine
        s = reading.state
        first_obj = reading.state["objects"].get(getattr(first_machine, "obj", None)) if lines else None
        handle = s.get("fixture_sites", {}).get(f"{getattr(first_machine, 'part', None)}_handle")
        gripping = s["gripper_command"] < 0.5 and s["gripper_opening"] > EMPTY_OPENING
        state_init = '{"i": 0}'
        if gripping and handle is not None and np.linalg.norm(np.subtract(s["ee_pos"], handle)) < 0.03:
            notes.append(f"the hand holds the {first_machine.part} handle: go on moving it from here")
        elif gripping and near_handle(s) and not (first_obj and holding(s, first_obj)):
            imports.add("from skills.scripted_plan import LetGo")
            plan_machines.insert(0, None)
            lines.insert(0, "    LetGo(),  # the hand holds something that is not the next goal's object: let go first")
            notes.append("the fingers are closed on something else (a handle?): release it and back off first")
        grips = {i: round(float(self._grip[id(m)]), 3) for i, m in enumerate(plan_machines) if id(m) in self._grip}
        mode = "open loop (one program for the episode)" if open_loop else f"{len(remaining)} goal(s) left"
        header = [f"# scripted coder: replan at step {reading.step}, {mode}"]
        header += [f"# {n}" for n in notes]
        body = ["def control(obs, J):", "    return run_plan(PLAN, STATE, obs, J, grip=GRIP.get(STATE['i'], 0.0))", ""]
        if paper:  # its own copies of the phase machines, and the rotational rows that J lacks
            imports = {_SEED_IMPORT.sub(r"from skills.scripted_\1 import", line) for line in imports}
            imports.add(f"from skills.{KINEMATICS_SKILL} import rotational_jacobian")
            body.insert(1, '    obs["ee_jacobian_rot"] = rotational_jacobian(obs["arm_qpos"])')
        code = "\n".join(
            [
                *header,
                *sorted(imports),
                "",
                "PLAN = [",
                *lines,
                "]",
                f"STATE = {state_init}",
                f"GRIP = {grips!r}  # PLAN index -> closing command while it lifts (else 0.0: full force)",
                "",
                "",
                *body,
            ]
        )
        parts = ["Plan: " + (", ".join(predicate_name(p) for p in remaining) or "nothing left; hold.")]
        skills = own_skills() if paper else {PLAN_SKILL: PLAN_SKILL_SOURCE}
        for name, source in skills.items():
            if name not in reading.skills:
                parts.append(f"# skills/{name}.py\n```python\n{source.rstrip()}\n```")
        parts.append(f"# control\n```python\n{code.rstrip()}\n```")
        return "\n\n".join(parts)

    def _vision_reply(self, reading: Reading, messages: list[dict]) -> str:
        """No poses in the prompt: a program that localizes from masks and depth (:mod:`agents.scripted_vision`)."""
        from agents.scripted_vision import vision_reply

        paper = reading.protocol == "paper"
        open_loop = reading.step == 0 and reading.steps_requested >= reading.horizon
        texts = "\n".join(message_text(m["content"]) for m in messages)
        code, notes, skills = vision_reply(
            reading.task,
            reading.step,
            open_loop,
            paper,
            texts,
            reading.perception == "vision+masks",
            live=message_text(messages[-1]["content"]),
            regions=reading.state.get("regions", {}),
        )
        wanted = {**(own_skills() if paper else {PLAN_SKILL: PLAN_SKILL_SOURCE}), **skills}
        parts = ["Plan: localize the goal's objects from the masks and depth each step, then pick and place."]
        parts += [
            f"# skills/{name}.py\n```python\n{source.rstrip()}\n```"
            for name, source in wanted.items()
            if name not in reading.skills
        ]
        parts.append(f"# control\n```python\n{code.rstrip()}\n```")
        return "\n\n".join(parts)

    def _adjust(self, machine: Any, reading: Reading, obs: dict[str, Any], first: bool) -> str | None:
        """Start phase (object already held), diagnosis of a miss, and the error model."""
        part = str(getattr(machine, "part", ""))
        handle = reading.state.get("fixture_sites", {}).get(f"{part}_handle") if part else None
        if handle is not None and first and (note := self._handle_miss(machine, reading, part, handle)):
            return note
        before = previous_list(reading.previous_code, part, "grasp_offset") if handle is not None else None
        if first and before is not None and handle is not None and reading.perception != "privileged":
            machine.grasp_offset = np.array(before)  # a search under way goes on from where it aimed
            handle = list(np.add(handle, before))
        if handle is not None and getattr(machine, "clear_z", None) and reading.state["gripper_command"] > 0.5:
            ee = reading.state["ee_pos"]
            if np.hypot(ee[0] - handle[0], ee[1] - handle[1]) < 0.03 and handle[2] < ee[2] < machine.clear_z:
                machine.clear_z = round(float(ee[2]), 4)  # already over the handle: go on down from here
                return f"the hand is over the {part} handle: continue the descent"
        if handle is not None:
            return None
        name = str(getattr(machine, "obj", ""))
        if name not in reading.state["objects"] or not hasattr(machine, "grasp_offset"):
            return None
        s, obj = reading.state, reading.state["objects"][name]
        if first and holding(s, obj):
            carry = previous_float(reading.previous_code, name, "carry_height")
            if carry is not None:  # keep the transport height planned before the object left its support
                machine.carry_height = carry
            at_height = s["ee_pos"][2] > machine.carry_height - 0.03
            if not np.any(machine.insert):  # keep the hand's heading: the object is already in it
                machine.fixed_yaw = yaw_of(s["ee_quat_wxyz"]) - np.pi / 2
                machine.turn = machine.turn if not at_height else 0.0  # a turn made on the way stays made
            way_in = np.hypot(*machine.insert[:2])
            offset = np.subtract(obj["pos"][:2], machine.place_pos[:2])
            if way_in and not at_height and np.hypot(*offset) < way_in + 0.1:  # rising here would hit the board
                return f"{name} is in the hand on the way into the shelf: go on in, level"
            if not at_height and np.hypot(*offset) < 0.04:  # over the place already: set it down
                return f"{name} is in the hand over its place: set it down and let go"
            if at_height:
                return f"{name} is in the hand at transport height: carry it to the goal"
            return f"{name} is in the hand: carry on from the lift"
        before = previous_list(reading.previous_code, name, "grasp_offset")
        if (
            first
            and before is not None
            and s["gripper_command"] < 0.5
            and s["gripper_opening"] > EMPTY_OPENING
            and obj["ee_distance"] < FAILED_GRASP_DISTANCE
        ):
            machine.grasp_offset = np.array(before)  # the last attempt, unchanged
            return f"the fingers are still closing at {name}: finish that grasp and see"
        planned = np.asarray(machine.grasp_offset, dtype=float).copy()
        if first and before is not None and reading.perception != "privileged":
            machine.grasp_offset = np.array(before)  # a search under way goes on from where it aimed
        grasp = np.array(obj["pos"]) + np.asarray(machine.grasp_offset, dtype=float)
        ee = np.array(s["ee_pos"])
        if (
            first
            and s["gripper_command"] > 0.5
            and s["gripper_opening"] > FREE_OPENING
            and np.linalg.norm(ee[:2] - grasp[:2]) < 0.015
            and grasp[2] - 0.02 < ee[2] < max(grasp[2] + 0.1, machine.carry_height) + 0.02
        ):
            return f"the open hand is over {name}: continue the descent"
        miss = self._diagnose(name, obj, s, reading) if first else None
        if miss and self.recover and reading.perception != "privileged":
            # the pose itself may be off (perception): search around it, along the fingers' closing line first
            yaw = grasp_yaw(obj["quat_wxyz"], obj["half_extents"], yaw_of(s["ee_quat_wxyz"]) - np.pi / 2)
            shift, tries = _search_shift(reading, name, yaw)
            machine.grasp_offset = planned + [*shift, 0.0]
            return (
                f"diagnosis: {miss}; the reported pose may be off: retrying {100 * np.hypot(*shift):.1f} cm "
                f"away (search try {tries + 1})"
            )
        if miss and self.recover:
            return f"diagnosis: {miss}; retrying the grasp at the planned point with a firm grip"
        # the object's resting place (to the mm) tells episodes apart without reading any seed
        where = str(np.round(obj["pos"], 3).tolist())
        kind = self.errors.draw(reading.task.name, reading.step, name, salt=where)
        if kind is None:
            return f"diagnosis: {miss}; no correction" if miss else None
        pos, ext = obs["objects"][name][:3], obs["object_extents"][name]
        offset = np.asarray(machine.grasp_offset, dtype=float).copy()
        grasp_z = max(pos[2], pos[2] + ext[2] - 0.04) + offset[2]
        if kind == "short":
            offset[2] += pos[2] + ext[2] + FINGER_PAD_DEPTH + SHORT_GAP - grasp_z
        elif kind == "slip":
            self._grip[id(machine)] = min(1.0, (2 * min(ext[0], ext[1]) + SLIP_LOOSEN) / 0.08)
        else:
            offset[:2] += self.errors.lateral_shift(reading.task.name, reading.step, name, where, max(ext[0], ext[1]))
        machine.grasp_offset = offset
        return f"{'miss noted earlier: ' + miss if miss else ''}".strip() or None  # the error itself goes unnoticed

    def _handle_miss(self, machine: Any, reading: Reading, part: str, handle: list[float]) -> str | None:
        """A handle grasp that closed on nothing (at the handle, or on a descent that stopped above it, the
        hand on the fixture): under imperfect perception, retry around the reported handle (``HANDLE_SEARCH``)."""
        s = reading.state
        ee, grasp = np.asarray(s["ee_pos"]), np.asarray(handle, dtype=float)
        before = previous_list(reading.previous_code, part, "grasp_offset")
        if before is not None:
            grasp = grasp + before  # where the last attempt aimed
        if s["gripper_command"] >= 0.5:
            return None
        # closed well above the handle: whatever the fingers pinch (the fixture's edge), it is not the handle
        stalled = bool(np.hypot(*(ee[:2] - grasp[:2])) < 0.04 and ee[2] > grasp[2] + 0.03)
        empty = s["gripper_opening"] <= EMPTY_OPENING and np.linalg.norm(ee - grasp) < FAILED_GRASP_DISTANCE
        if not (stalled or empty):
            return None
        what = "the descent to" if stalled else "the grasp of"
        how = "stopped above it (on the fixture)" if stalled else "closed on nothing"
        if reading.perception == "privileged" or not self.recover:
            return f"diagnosis: {what} the {part} handle {how}; retrying at the handle"
        end = s.get("fixture_sites", {}).get(f"{part}_handle_end", handle)
        out = np.subtract(end, handle)[:2]
        out = out / max(float(np.linalg.norm(out)), 1e-9)
        tries = sum(
            line.startswith("# diagnosis:") and part in line for reply in reading.replies for line in reply.splitlines()
        )
        kind = "empty" if not stalled else "on_handle" if ee[2] < grasp[2] + ON_HANDLE_STALL else "on_fixture"
        sequence = HANDLE_SEARCH[kind]
        along, side = sequence[tries % len(sequence)]
        shift = along * out + side * np.array([-out[1], out[0]])
        machine.grasp_offset = np.asarray(machine.grasp_offset, dtype=float) + [*shift, 0.0]
        return (
            f"diagnosis: {what} the {part} handle {how}; the reported handle may be off: retrying "
            f"{100 * along:+.1f} cm out along it, {100 * side:+.1f} cm sideways (search try {tries + 1})"
        )

    def _diagnose(self, name: str, obj: dict, state: dict, reading: Reading) -> str | None:
        """The failure signature in the numeric state, named; None when there is none."""
        ee = np.array(state["ee_pos"])
        pos, ext = np.array(obj["pos"]), np.array(obj["half_extents"])
        tried = reading.previous_code is not None and repr(name) in reading.previous_code
        moved = name in reading.delta.get("objects_moved", {})
        empty = state["gripper_command"] < 0.5 and state["gripper_opening"] <= EMPTY_OPENING
        if empty and obj["ee_distance"] < FAILED_GRASP_DISTANCE:
            side = float(np.linalg.norm(ee[:2] - pos[:2]))
            above = float(ee[2] - (pos[2] + ext[2]))
            if side > max(ext[0], ext[1]):
                return f"the grasp missed {name} sideways: the fingers closed {side * 100:.1f} cm from its centre"
            if above > 0:
                return f"the grasp closed short: the fingers shut {above * 100:.1f} cm above {name} and lifted empty"
            return f"the grasp of {name} closed on nothing"
        closed_before = "gripper command changed" in reading.previous_actions
        if tried and closed_before and not holding(state, obj):
            how = "moved" if moved else "stayed down"
            return (
                f"the grasp of {name} slipped: the fingers closed on it in the last block, but it {how} and is "
                "neither in the hand nor at the goal"
            )
        return None
