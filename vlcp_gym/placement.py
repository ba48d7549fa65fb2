"""Initial placements: sample every object's pose from its region, without overlaps.

A region named in ``On(instance, region)`` (or ``In``) is a region of the scene layout (a
rectangle on the work surface, whose top is z = 0), a region of another instance
(``<owner>_<key>``, e.g. ``microwave_1_top_side``): a :class:`~vlcp_gym.objects.Region`
box in the owner's frame, on whose lower face the instance is set down, or another
object itself (``On(bowl_1, cookies_1)``: on its top). Owners are placed before what
stands on them; the env's settling then lets each come to rest there.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Protocol

import numpy as np

from tasks import TaskSpec
from vlcp_gym.errors import VLCPError
from vlcp_gym.objects import Region, get_object
from vlcp_gym.scene import SceneLayout, SurfaceRegion

CLEARANCE = 0.015
"""Minimum gap between two objects' footprint circles at reset (m)."""
DROP_GAP = 0.001
"""Height (m) above its support at which an object is set down before settling."""

Pose = tuple[np.ndarray, np.ndarray]
Support = tuple[str, "SurfaceRegion | Region"]
"""Where an instance starts: ``("", scene rectangle)`` or ``(owner instance, box in the owner's frame)``."""


class Placeable(Protocol):
    """What the sampler needs of a thing it places: its size and its own regions (read-only:
    an :class:`~vlcp_gym.objects.ObjectModel`, a :class:`~vlcp_gym.fixtures.PlacedFixture`, an
    :class:`~vlcp_gym.articulation.Anchor`)."""

    @property
    def half_extents(self) -> tuple[float, float, float]: ...

    @property
    def regions(self) -> Mapping[str, Region]: ...


class PlacementError(VLCPError, RuntimeError):
    """The sampler found no overlap-free placement (regions too small for the objects)."""


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_yaw(quat: np.ndarray) -> float:
    """Heading (rad) of a body's x axis in the world xy plane, from its quaternion (w, x, y, z).

    The env's copy of the seed skills' ``yaw_of`` (``skills_lib/skills/pick_place.py``): neither side
    may import the other (vlcp_gym imports nothing from skills_lib; the seed skills run in the
    sandbox on numpy alone), so each keeps one, and tests/test_units.py checks that they agree.
    ``agents`` imports ``yaw_of``."""
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def split_region(name: str, instances: Iterable[str]) -> tuple[str, str]:
    """``"basket_1_contain_region"`` -> ``("basket_1", "contain_region")``, or ``("", name)``."""
    for instance in sorted(instances, key=len, reverse=True):
        if name.startswith(instance + "_"):
            return instance, name[len(instance) + 1 :]
    return "", name


def default_models(task: TaskSpec) -> dict[str, Placeable]:
    """Instance -> library model for every object of ``task``."""
    return {name: get_object(category) for name, category in task.objects.items()}


def sample_placements(
    task: TaskSpec,
    layout: SceneLayout,
    rng: np.random.Generator,
    models: Mapping[str, Placeable] | None = None,
    restarts: int = 20,
) -> dict[str, Pose]:
    """``{instance: (position, quaternion wxyz)}`` for every instance in ``models``.

    ``models`` defaults to the task's objects (fixtures placed by the scene may be
    added by the caller). Each ``On(instance, region)`` of the task's ``init`` puts the
    instance's footprint centre uniformly in the region with a yaw drawn from the
    region's range (a full turn on another instance's region); a draw closer than
    ``CLEARANCE`` to something already on the same support is redrawn, and when an
    instance finds no room the whole scene is drawn again.
    """
    models = default_models(task) if models is None else models
    for _ in range(restarts):
        placed = _try_placements(task, layout, models, rng)
        if placed is not None:
            return placed
    raise PlacementError(
        f"no overlap-free placement for task {task.name!r} in {restarts} attempts: "
        f"the regions of scene {layout.name} are too small for its objects"
    )


def top_region(model: Placeable) -> Region:
    """The region just over an object's top face: where another object stands on it."""
    hx, hy, hz = model.half_extents
    return Region((0.0, 0.0, hz + 0.01), (hx, hy, 0.01))


def _placement_order(
    task: TaskSpec, layout: SceneLayout, models: Mapping[str, Placeable]
) -> list[tuple[str, str, SurfaceRegion | Region]]:
    """``[(instance, owner, region)]`` with every owner before what stands on it."""
    pending: dict[str, Support] = {}
    for head, instance, region_name, *_ in (p for p in task.init if len(p) >= 3):  # not Open(x)
        if head not in ("On", "In") or instance not in models:
            continue
        if region_name in layout.regions:
            pending[instance] = ("", layout.regions[region_name])
            continue
        if region_name in models:  # on another object
            pending[instance] = (region_name, top_region(models[region_name]))
            continue
        owner, key = split_region(region_name, models)
        region = models[owner].regions.get(key) if owner else None
        if region is None:
            raise PlacementError(
                f"task {task.name!r} places {instance!r} in region {region_name!r}, which neither scene "
                f"{layout.name} nor an instance defines; scene regions: {', '.join(sorted(layout.regions))}"
            )
        pending[instance] = (owner, region)
    missing = set(models) - set(pending)
    if missing:
        raise PlacementError(f"task {task.name!r} gives no initial region for {sorted(missing)}")
    order: list[tuple[str, str, SurfaceRegion | Region]] = []
    done = {""}
    while pending:
        ready = [i for i, (owner, _) in pending.items() if owner in done]
        if not ready:
            raise PlacementError(f"task {task.name!r}: circular supports among {sorted(pending)}")
        for instance in ready:
            order.append((instance, *pending.pop(instance)))
            done.add(instance)
    return order


def _try_placements(
    task: TaskSpec,
    layout: SceneLayout,
    models: Mapping[str, Placeable],
    rng: np.random.Generator,
    max_draws: int = 50,
) -> dict[str, Pose] | None:
    placed: dict[str, Pose] = {}
    circles: dict[str, list[tuple[np.ndarray, float]]] = {}  # support -> footprints on it
    for instance, owner, region in _placement_order(task, layout, models):
        half = models[instance].half_extents
        radius = float(np.hypot(half[0], half[1]))
        round_radius = getattr(models[instance], "round_radius", None)  # ObjectModel's, for a bowl or plate
        if layout.exact_footprints and round_radius:
            radius = float(round_radius)
        taken = circles.setdefault(owner, [])
        for _ in range(max_draws):
            xy, bottom, yaw = _draw(region, placed.get(owner), radius, rng)
            if all(np.linalg.norm(xy - c) >= radius + r + CLEARANCE for c, r in taken):
                break
        else:
            return None
        placed[instance] = (np.array([xy[0], xy[1], bottom + half[2] + DROP_GAP]), yaw_quat(yaw))
        taken.append((xy, radius))
    return placed


def _draw(
    region: SurfaceRegion | Region, owner_pose: Pose | None, radius: float, rng: np.random.Generator
) -> tuple[np.ndarray, float, float]:
    """A footprint centre (world xy), the support height and a yaw inside ``region``.

    On another instance's region the whole footprint (of ``radius``) stays inside it.
    """
    if isinstance(region, SurfaceRegion):  # a rectangle on the work surface
        xy = np.asarray(region.center) + rng.uniform(-1, 1, 2) * np.asarray(region.half_size)
        return xy, 0.0, rng.uniform(*region.yaw_range)
    if owner_pose is None:
        raise PlacementError(f"a region of an instance ({region}) was drawn before its owner was placed")
    pos, quat = owner_pose
    owner_yaw = quat_yaw(quat)
    c, s = np.cos(owner_yaw), np.sin(owner_yaw)
    room = np.maximum(np.asarray(region.half_size[:2]) - radius, 0.0)
    local = np.asarray(region.center[:2]) + rng.uniform(-1, 1, 2) * room
    xy = pos[:2] + np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])
    bottom = pos[2] + region.center[2] - region.half_size[2]
    return xy, bottom, rng.uniform(-np.pi, np.pi)
