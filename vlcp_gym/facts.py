"""Constant facts of the suite that any policy may be told: the arm's joint ranges and home pose,
and the thresholds at which the predicates call a part open or an object at rest.

These hold for every task and episode (no pose, nothing seeded), so a prompt can state them
once; what changes per episode reaches a policy through the observation only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache


@dataclass(frozen=True)
class PartThreshold:
    """Where the predicates of one kind of moving part switch, and the fixtures that have it.

    Attributes:
        kind: ``drawer`` (slide, m), ``door`` or ``knob`` (hinge, rad).
        categories: fixture categories with a part of this kind and these thresholds.
        open_at: ``Open`` / ``TurnOn`` hold at or beyond this joint position.
        closed_at: ``Close`` / ``TurnOff`` hold at or below it.
    """

    kind: str
    categories: tuple[str, ...]
    open_at: float
    closed_at: float


@dataclass(frozen=True)
class SuiteFacts:
    """See the module docstring. Joint values are in rad, in the order ``panda/joint1..7``."""

    joint_low: tuple[float, ...]
    joint_high: tuple[float, ...]
    home_qpos: tuple[float, ...]
    part_thresholds: tuple[PartThreshold, ...]
    rest_speed: float
    """m/s: an object slower than this is at rest (``On`` and ``In`` need it)."""
    on_xy_tolerance: float
    """m: ``On(a, b)`` needs ``a`` within this of ``b``'s centre, horizontally."""


@cache
def suite_facts() -> SuiteFacts:
    """The facts of this suite (loads MuJoCo to read the Panda's joint ranges)."""
    from vlcp_gym.fixtures import all_fixtures
    from vlcp_gym.predicates import ON_XY_TOLERANCE, REST_SPEED
    from vlcp_gym.robot import ARM_JOINTS, HOME_QPOS, load_panda

    model = load_panda().compile()
    low, high = model.jnt_range[[model.joint(j.removeprefix("panda/")).id for j in ARM_JOINTS]].T
    seen: dict[tuple[str, float, float], list[str]] = {}
    for category, fixture in sorted(all_fixtures().items()):
        for part in getattr(fixture, "parts", ()):
            categories = seen.setdefault((part.kind, part.open_at, part.closed_at), [])
            if category not in categories:
                categories.append(category)
    thresholds = tuple(PartThreshold(kind, tuple(cats), o, c) for (kind, o, c), cats in seen.items())
    return SuiteFacts(
        joint_low=tuple(map(float, low)),
        joint_high=tuple(map(float, high)),
        home_qpos=tuple(map(float, HOME_QPOS)),
        part_thresholds=thresholds,
        rest_speed=REST_SPEED,
        on_xy_tolerance=ON_XY_TOLERANCE,
    )


@dataclass(frozen=True)
class MovingPart:
    """A moving part of a scene's fixture, by name only (no pose or size).

    Attributes:
        joint: the joint's name, ``<fixture>_<name>`` (``wooden_cabinet_1_top_drawer``).
        fixture: the fixture instance (``wooden_cabinet_1``).
        name: the part's name on its fixture (``top_drawer``).
        kind: ``drawer``, ``door`` or ``knob``.
    """

    joint: str
    fixture: str
    name: str
    kind: str


def moving_parts(fixtures: dict[str, str], target: str) -> list[MovingPart]:
    """The moving parts that a predicate on ``target`` looks at, in a scene whose fixtures are
    ``fixtures`` (instance -> category, as ``tasks.TaskSpec.fixtures`` gives them): every part of a
    fixture, or the one part that a region rides on (a drawer's inside).

    Raises:
        UnknownPartError: ``target`` is neither a fixture of the scene nor a region on a moving part.
    """
    from vlcp_gym.articulation import parts_of
    from vlcp_gym.fixtures import PlacedFixture, all_fixtures

    library = all_fixtures()
    placed = {inst: PlacedFixture(inst, library[cat]) for inst, cat in fixtures.items() if cat in library}
    return [MovingPart(joint, joint[: -len(p.name) - 1], p.name, p.kind) for joint, p in parts_of(placed, target)]
