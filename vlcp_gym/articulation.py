"""Articulated fixtures at run time: joint states, sites, initial states and predicates.

A part's joint position ``q`` is 0 when it is closed (off) and grows as it opens:

==========  =========================  ==========================  ==========
part        ``Open`` / ``TurnOn``      ``Close`` / ``TurnOff``     travel
==========  =========================  ==========================  ==========
drawer      q >= 0.11 m (half travel)  q <= 0.011 m (5 % travel)   0.22 m
door        q >= 0.95 rad (half)       q <= 0.09 rad (5 %)         1.9 rad
knob        q >= 0.5 rad               q <= 0.15 rad               1.6 rad
==========  =========================  ==========================  ==========

``Open(<fixture>_<region>)`` / ``Close(...)`` look at the part that carries the region
(``wooden_cabinet_1_top_region``: the top drawer). ``Open(<fixture>)`` holds when any of
its parts is open, ``Close(<fixture>)`` when all are closed; ``Turnon`` / ``Turnoff``
likewise for knobs. A task's ``init`` may say ``Open``, ``Close`` or ``Turnon``: the part
starts at a position drawn from its ``init_open`` range, or at 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from gymnasium import spaces

from tasks import OPENING_HEADS, TaskSpec
from vlcp_gym.errors import UnknownPartError
from vlcp_gym.fixtures import FixtureModel, Part, PlacedFixture, get_fixture
from vlcp_gym.objects import Region
from vlcp_gym.placement import split_region
from vlcp_gym.scene import SceneLayout


@dataclass(frozen=True)
class Anchor:
    """A fixed fixture for the sampler: no footprint of its own (layouts keep object
    regions clear of fixtures), only its height and its regions."""

    half_extents: tuple[float, float, float]
    regions: dict[str, Region]


def parts_of(placed: dict[str, PlacedFixture], target: str) -> list[tuple[str, Part]]:
    """``[(joint name, part)]`` that a predicate on ``target`` (fixture or region) looks at."""
    if target in placed:
        return [(f"{target}_{p.name}", p) for p in placed[target].model.parts]
    instance, key = split_region(target, placed)
    model: FixtureModel | None = placed[instance].model if instance else None
    part_name = model.region_parts.get(key) if model else None
    if model is None or part_name is None:
        raise UnknownPartError(
            f"{target!r} is neither a fixture nor a region on a moving part; fixtures: "
            f"{', '.join(sorted(placed)) or 'none'}"
        )
    return [(f"{instance}_{part_name}", next(p for p in model.parts if p.name == part_name))]


class FixtureSet:
    """The articulated fixtures of one compiled scene.

    Args:
        layout: the scene layout whose ``placed_fixtures`` were built.
        model: the compiled model.
    """

    def __init__(self, layout: SceneLayout, model: mujoco.MjModel):
        self.placed = {
            inst: PlacedFixture(inst, get_fixture(pose.category)) for inst, pose in layout.placed_fixtures.items()
        }
        self.joints = [f"{inst}_{part.name}" for inst, p in self.placed.items() for part in p.model.parts]
        self._qadr = np.array([model.joint(j).qposadr[0] for j in self.joints], dtype=int)
        prefixes = tuple(self.placed)
        self.sites = [model.site(i).name for i in range(model.nsite) if model.site(i).name.startswith(prefixes)]
        self._site_ids = np.array([model.site(s).id for s in self.sites], dtype=int)
        self._initial_q = np.zeros(len(self.joints))
        self._init_regions = dict(layout.init_regions)

    def parts(self, target: str) -> list[tuple[str, Part]]:
        return parts_of(self.placed, target)

    def anchors(self) -> dict[str, Anchor]:
        """The fixtures as the placement sampler sees them (owners of regions objects start on).

        A region that rides on a drawer is where the drawer stands after
        :meth:`set_initial_state` (pulled out when the task starts it open); the layout's
        ``init_regions`` replace the fixture's own regions."""
        q = dict(zip(self.joints, self._initial_q, strict=True))
        anchors = {}
        for inst, p in self.placed.items():
            # The layout may narrow a region for reset (the part of a top nearer the robot).
            regions = {key: self._init_regions.get(f"{inst}_{key}", r) for key, r in p.regions.items()}
            for key, part in p.model.region_parts.items():
                slide = q.get(f"{inst}_{part}", 0.0)
                kind = next(x.kind for x in p.model.parts if x.name == part)
                if kind == "drawer" and slide:  # drawers slide toward the fixture's -x
                    r = regions[key]
                    regions[key] = Region((r.center[0] - slide, *r.center[1:]), r.half_size)
            anchors[inst] = Anchor((0.0, 0.0, p.half_extents[2]), regions)
        return anchors

    def set_initial_state(
        self, task: TaskSpec, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        """Put every part where the task's ``init`` says (closed unless ``Open``/``Turnon``)."""
        data.qpos[self._qadr] = 0.0
        for head, *args in task.init:
            if head in OPENING_HEADS and len(args) == 1:
                for joint, part in self.parts(args[0]):
                    data.qpos[model.joint(joint).qposadr[0]] = rng.uniform(*part.init_open)
        self._initial_q = data.qpos[self._qadr].copy()

    def joint_positions(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """``{joint: (1,) position}`` of every moving part."""
        q = data.qpos[self._qadr]
        return {joint: q[i : i + 1].copy() for i, joint in enumerate(self.joints)}

    def site_positions(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """``{site: (3,) world position}`` of every handle, hinge and region site."""
        xyz = data.site_xpos[self._site_ids]
        return {site: xyz[i].copy() for i, site in enumerate(self.sites)}

    def observation_spaces(self) -> dict[str, spaces.Dict]:
        """The ``fixtures`` and ``fixture_sites`` spaces; none in scenes without fixtures
        (Gymnasium rejects an empty ``Dict`` space)."""
        box = lambda shape: spaces.Box(-np.inf, np.inf, shape, np.float64)  # noqa: E731
        out = {
            "fixtures": spaces.Dict({j: box((1,)) for j in self.joints}),
            "fixture_sites": spaces.Dict({s: box((3,)) for s in self.sites}),
        }
        return {key: space for key, space in out.items() if len(space.spaces)}

    def observation(self, data) -> dict[str, dict[str, np.ndarray]]:
        """The observation entries matching :meth:`observation_spaces`."""
        out = {}
        if self.joints:
            out["fixtures"] = self.joint_positions(data)
        if self.sites:
            out["fixture_sites"] = self.site_positions(data)
        return out


def _joint_check(
    state, task: TaskSpec, target: str, opened: bool, any_part: bool, kinds: tuple[str, ...]
) -> Callable[[], bool]:
    placed = {k: v for k, v in state.models.items() if isinstance(v, PlacedFixture)}
    parts = [(j, p) for j, p in parts_of(placed, target) if p.kind in kinds]
    if not parts:
        raise UnknownPartError(f"{target!r} has no part of kind {' or '.join(kinds)}")
    adr = np.array([state.model.joint(j).qposadr[0] for j, _ in parts], dtype=int)
    bound = np.array([p.open_at if opened else p.closed_at for _, p in parts])
    data = state.data

    def check() -> bool:
        q = data.qpos[adr]
        hit = q >= bound if opened else q <= bound
        return bool(hit.any() if any_part else hit.all())

    return check


def _open(state, task, target):
    return _joint_check(state, task, target, opened=True, any_part=True, kinds=("drawer", "door"))


def _close(state, task, target):
    return _joint_check(state, task, target, opened=False, any_part=False, kinds=("drawer", "door"))


def _turn_on(state, task, target):
    return _joint_check(state, task, target, opened=True, any_part=True, kinds=("knob",))


def _turn_off(state, task, target):
    return _joint_check(state, task, target, opened=False, any_part=False, kinds=("knob",))


BUILDERS = {
    "Open": _open,
    "Close": _close,
    "Turnon": _turn_on,
    "Turnoff": _turn_off,
    "TurnOn": _turn_on,
    "TurnOff": _turn_off,
}
"""Predicate head -> builder ``(state, task, target)``, merged into ``predicates._BUILDERS``."""
