"""The scripted coder behind ``model="vlcp/scripted"``: writes control code from the messages.

It reads only what a real model gets: the task id in Block C (the goal predicates come
from the task's public definition in ``tasks``), the learned skills in Block B, and the
live turn's numeric state, previous code and errors. It plans each goal with the
scripted expert's planner on a pseudo-observation rebuilt from that JSON, and writes a
program that constructs the same seed-skill phase machines (``skills.pick_place``...):
there is no second copy of motion code. At its first replan it writes the skill
``skills/scripted_plan.py`` (a plan runner) that every later program imports.

Error model (seeded by ``seed``, the task id and the step; ``error_rate`` per new grasp
attempt), the failure signatures the paper reports:

* ``short``: the fingers close about a centimetre above the object and lift empty;
* ``lateral``: the grasp point is shifted sideways by the object's half width plus
  1-2 cm, so the fingers clip or miss the object;
* ``slip``: the grip loosens while lifting (the fingers open to just wider than the
  object), so the object slips out of the hand.

When a later replan shows a miss in the numeric state (hand at the object, gripper
closed on nothing, object still down) it diagnoses it, names it in a code comment and
retries without the error. In open loop (one request for the whole horizon) it writes
one program from its first reading, as Code-as-Policies would.
"""

from __future__ import annotations

import inspect
import json
import re
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from tasks import TaskSpec, all_tasks

ERROR_KINDS = ("short", "lateral", "slip")
PLAN_SKILL = "scripted_plan"
PLAN_SKILL_SOURCE = '''"""Run a list of phase machines (objects with .phase and .step(obs, J)) in order."""
from .gripper import CLOSED, OPEN
from .motion import hold


def run_plan(plan, state, obs, J, grip=CLOSED):
    """Step the first unfinished machine; hold closed after a missed grasp (wait for a replan).

    ``grip`` is the closing command while lifting (0: full force).
    """
    while state["i"] < len(plan):
        machine = plan[state["i"]]
        if getattr(machine, "misses", 0) > 0:
            return hold(obs["arm_ctrl"], CLOSED)
        if machine.phase != "done":
            action = machine.step(obs, J)
            if grip > CLOSED and machine.phase == "lift":
                action[7] = max(action[7], grip)
            return action
        state["i"] += 1
    return hold(obs["arm_ctrl"], OPEN)
'''
FINGER_PAD_DEPTH = 0.012
"""How far the finger pads reach below the tool centre (m)."""
SHORT_GAP = 0.01
"""``short``: the pads close this far above the object's top (m)."""
SLIP_LOOSEN = 0.006
"""``slip``: while lifting, the fingers open to the object's width plus this (m): it slips out."""
FAILED_GRASP_DISTANCE = 0.13
EMPTY = 0.004


class ScriptedCoderError(ValueError):
    """The messages lack something the scripted coder needs (the message says what)."""


@dataclass(frozen=True)
class ErrorModel:
    """Seeded grasp errors: ``rate`` per new grasp attempt, drawn among ``kinds``."""

    rate: float = 0.0
    kinds: tuple[str, ...] = ERROR_KINDS
    seed: int = 0

    def __post_init__(self):
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"error_rate must be in [0, 1]; got {self.rate}")
        unknown = set(self.kinds) - set(ERROR_KINDS)
        if unknown:
            raise ValueError(f"unknown error kinds {sorted(unknown)}; kinds: {ERROR_KINDS}")

    def draw(self, task_id: str, step: int, obj: str) -> str | None:
        rng = np.random.default_rng([self.seed, zlib.crc32(task_id.encode()), step, zlib.crc32(obj.encode())])
        return str(rng.choice(self.kinds)) if self.kinds and rng.random() < self.rate else None


@dataclass
class Reading:
    """What the scripted coder took from the messages."""

    task: TaskSpec
    step: int
    steps_requested: int
    horizon: int
    state: dict[str, Any]
    delta: dict[str, Any]
    previous_code: str | None
    previous_actions: str
    skills: set[str]


def _texts(content: Any) -> str:
    if isinstance(content, str):
        return content
    return "\n".join(b.get("text", "") for b in content if isinstance(b, dict) and b.get("type") == "text")


def _json_after(text: str, label: str) -> dict[str, Any]:
    at = text.find(label)
    if at < 0:
        raise ScriptedCoderError(f"the live turn has no '{label}' section")
    return json.JSONDecoder().raw_decode(text[at + len(label) :].lstrip())[0]


def read_messages(messages: list[dict]) -> Reading:
    """Parse the request of one replan (as built by ``agents.prompt``)."""
    system = _texts(messages[0]["content"])
    match = re.search(r"^Task id: (\S+)$", system, re.MULTILINE)
    if not match:
        raise ScriptedCoderError("the system prompt has no 'Task id:' line (Block C)")
    task = next((t for t in all_tasks() if match.group(1) in (t.name, t.alias)), None)
    if task is None:
        raise ScriptedCoderError(f"task id {match.group(1)!r} is not a task of the suite")
    live = _texts(messages[-1]["content"])
    now = re.search(r"## Now: step (\d+) of at most (\d+)", live)
    want = re.search(r"Write the control for the next (\d+) steps", live)
    if not now or not want:
        raise ScriptedCoderError("the live turn does not say the current step and how many steps to write")
    code = re.search(r"Code that ran in that block:\n```python\n(.*?)```", live, re.DOTALL)
    actions = re.search(r"Its actions:\n(.*?)(?:\n## |\Z)", live, re.DOTALL)
    return Reading(
        task=task, step=int(now.group(1)), steps_requested=int(want.group(1)), horizon=int(now.group(2)),
        state=_json_after(live, "Numeric state (JSON):"), delta=_json_after(live, "Change since the last replan (JSON):"),
        previous_code=code.group(1) if code else None,
        previous_actions=actions.group(1) if actions else "",
        skills=set(re.findall(r"^# skills/([a-z0-9_]+)\.py$", system, re.MULTILINE)),
    )


def pseudo_obs(state: dict[str, Any]) -> dict[str, Any]:
    """An observation dict rebuilt from the JSON numeric state (what the planner reads)."""
    def quat(q):
        q = np.asarray(q, dtype=float)
        return q / max(np.linalg.norm(q), 1e-9)

    return {
        "ee_pos": np.array(state["ee_pos"]), "ee_quat": quat(state["ee_quat_wxyz"]),
        "arm_qpos": np.array(state["arm_qpos"]), "arm_ctrl": np.array(state["arm_ctrl"]),
        "gripper_opening": np.array([state["gripper_opening"]]),
        "objects": {n: np.r_[o["pos"], quat(o["quat_wxyz"])] for n, o in state["objects"].items()},
        "object_extents": {n: np.array(o["half_extents"]) for n, o in state["objects"].items()},
        "fixtures": {k: np.array([v]) for k, v in state.get("fixtures", {}).items()},
        "fixture_sites": {k: np.array(v) for k, v in state.get("fixture_sites", {}).items()},
    }


def _literal(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return repr([round(float(v), 4) for v in value.ravel()])
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    if isinstance(value, (float, np.floating)):
        return repr(round(float(value), 4))
    if isinstance(value, np.integer):
        return repr(int(value))
    return repr(value)


def constructor_source(machine: Any) -> tuple[str, str]:
    """``(import line, constructor expression)`` that rebuilds ``machine`` in generated code."""
    cls = type(machine)
    if not cls.__module__.startswith("skills_lib.skills."):
        raise ScriptedCoderError(f"{cls.__name__} is not a seed skill (module {cls.__module__}); cannot write it")
    module = "skills." + cls.__module__.rsplit(".", 1)[-1]
    state = vars(machine)
    args = []
    for name, param in inspect.signature(cls).parameters.items():
        attr = next((a for a in (name, f"fixed_{name}", f"_{name}") if a in state), None)
        if attr is None:
            if param.default is inspect.Parameter.empty:
                raise ScriptedCoderError(f"{cls.__name__}({name}=...) is not stored on the instance; cannot write it")
            continue
        args.append(f"{name}={_literal(state[attr])}")
    expr = f"{cls.__name__}({', '.join(args)})"
    rebuilt = vars(eval(expr, {cls.__name__: cls}))  # noqa: S307 - our own generated literal
    for key, value in state.items():
        if key != "phase" and not _same(value, rebuilt.get(key)):
            raise ScriptedCoderError(f"{expr} does not rebuild {cls.__name__}.{key}={value!r}; cannot write it")
    return f"from {module} import {cls.__name__}", expr


def _same(a: Any, b: Any) -> bool:
    try:
        if isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, (np.ndarray, list, tuple)):
            return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), atol=1e-4)
        if isinstance(a, float) or isinstance(b, float):
            return abs(float(a) - float(b)) < 1e-4
    except (TypeError, ValueError):
        return False
    return a == b


def goal_name(predicate: tuple[str, ...]) -> str:
    return f"{predicate[0]}({', '.join(predicate[1:])})"


class ScriptedCoder:
    """Writes the reply text of one replan from its messages (see the module docstring)."""

    def __init__(self, errors: ErrorModel | None = None, recover: bool = True):
        self.errors = errors or ErrorModel()
        self.recover = recover

    def reply(self, messages: list[dict]) -> str:
        reading = read_messages(messages)
        self._grip = 0.0
        from agents.expert import ScriptedExpert  # the planner; imported late (it pulls in tasks data)

        obs = pseudo_obs(reading.state)
        expert = ScriptedExpert(reading.task)
        expert.reset(obs, {})
        done = reading.state.get("goal_predicates", {})
        open_loop = reading.step == 0 and reading.steps_requested >= reading.horizon
        remaining = [p for p in expert._goals if open_loop or not done.get(goal_name(p), False)]
        notes, lines, post, imports = [], [], [], {"from skills.scripted_plan import run_plan"}
        for i, predicate in enumerate(remaining):
            machine = expert._subtask(predicate, obs)
            note = self._adjust(machine, reading, obs, first=i == 0)
            if note:
                notes.append(note)
            imp, expr = constructor_source(machine)
            imports.add(imp)
            lines.append(f"    {expr},  # {goal_name(predicate)}")
            if i == 0 and machine.phase != "approach":
                post.append(f"PLAN[0].phase = {machine.phase!r}  # the object is already in the hand")
        header = [f"# scripted coder: replan at step {reading.step}, "
                  f"{'open loop (one program for the episode)' if open_loop else f'{len(remaining)} goal(s) left'}"]
        header += [f"# {n}" for n in notes]
        code = "\n".join([*header, *sorted(imports), "", "PLAN = [", *lines, "]", *post, 'STATE = {"i": 0}',
                          f"GRIP = {round(float(self._grip), 3)!r}  # closing command (0.0: full force)", "", "",
                          "def control(obs, J):", "    return run_plan(PLAN, STATE, obs, J, grip=GRIP)", ""])
        parts = ["Plan: " + (", ".join(goal_name(p) for p in remaining) or "nothing left; hold.")]
        if PLAN_SKILL not in reading.skills:
            parts.append(f"# skills/{PLAN_SKILL}.py\n```python\n{PLAN_SKILL_SOURCE.rstrip()}\n```")
        parts.append(f"# control\n```python\n{code.rstrip()}\n```")
        return "\n\n".join(parts)

    def _adjust(self, machine: Any, reading: Reading, obs: dict[str, Any], first: bool) -> str | None:
        """Start phase (object already held), diagnosis of a miss, and the error model."""
        name = getattr(machine, "obj", None)
        if name not in reading.state["objects"] or not hasattr(machine, "grasp_offset"):
            return None
        s, obj = reading.state, reading.state["objects"][name]
        width = 2 * max(obj["half_extents"][:2])
        if first and s["gripper_command"] < 0.95 and EMPTY < s["gripper_opening"] < width + 0.01 \
                and obj["ee_distance"] < 0.1:
            machine.phase = "lift"
            return f"{name} is in the hand: carry on from the lift"
        miss = self._diagnose(name, obj, s, reading) if first else None
        if miss and self.recover:
            return f"diagnosis: {miss}; retrying the grasp at the planned point with a firm grip"
        kind = self.errors.draw(reading.task.name, reading.step, name)
        if kind is None:
            return f"diagnosis: {miss}; no correction" if miss else None
        pos, ext = obs["objects"][name][:3], obs["object_extents"][name]
        offset = np.asarray(machine.grasp_offset, dtype=float).copy()
        grasp_z = max(pos[2], pos[2] + ext[2] - 0.04) + offset[2]
        if kind == "short":
            offset[2] += pos[2] + ext[2] + FINGER_PAD_DEPTH + SHORT_GAP - grasp_z
        elif kind == "slip":
            self._grip = min(1.0, (2 * min(ext[0], ext[1]) + SLIP_LOOSEN) / 0.08)
        else:
            rng = np.random.default_rng([self.errors.seed, reading.step, 7])
            angle = rng.uniform(0, 2 * np.pi)
            offset[:2] += (max(ext[0], ext[1]) + rng.uniform(0.01, 0.02)) * np.array([np.cos(angle), np.sin(angle)])
        machine.grasp_offset = offset
        return f"{'miss noted earlier: ' + miss if miss else ''}".strip() or None  # the error itself goes unnoticed

    def _diagnose(self, name: str, obj: dict, state: dict, reading: Reading) -> str | None:
        """The failure signature in the numeric state, named; None when there is none."""
        ee = np.array(state["ee_pos"])
        pos, ext = np.array(obj["pos"]), np.array(obj["half_extents"])
        tried = reading.previous_code is not None and repr(name) in reading.previous_code
        moved = name in reading.delta.get("objects_moved", {})
        empty = state["gripper_command"] < 0.5 and state["gripper_opening"] <= EMPTY
        if empty and obj["ee_distance"] < FAILED_GRASP_DISTANCE:
            side = float(np.linalg.norm(ee[:2] - pos[:2]))
            above = float(ee[2] - (pos[2] + ext[2]))
            if side > max(ext[0], ext[1]):
                return f"the grasp missed {name} sideways: the fingers closed {side * 100:.1f} cm from its centre"
            if above > 0:
                return f"the grasp closed short: the fingers shut {above * 100:.1f} cm above {name} and lifted empty"
            return f"the grasp of {name} closed on nothing"
        closed_before = "gripper command changed" in reading.previous_actions
        if tried and closed_before and obj["ee_distance"] > 0.1:
            how = "moved" if moved else "stayed down"
            return (f"the grasp of {name} slipped: the fingers closed on it in the last block, but it {how} and is "
                    "neither in the hand nor at the goal")
        return None
