"""Initial placements: sample every object's pose from its region, without overlaps."""

from __future__ import annotations

import numpy as np

from tasks import TaskSpec
from vlcp_gym.objects import get_object
from vlcp_gym.scene import SceneLayout

CLEARANCE = 0.015
"""Minimum gap between two objects' footprint circles at reset (m)."""


class PlacementError(RuntimeError):
    """The sampler found no overlap-free placement (regions too small for the objects)."""


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def sample_placements(
    task: TaskSpec, layout: SceneLayout, rng: np.random.Generator, restarts: int = 20
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{instance: (position, quaternion wxyz)}`` for every object of ``task``.

    Each ``On(object, region)`` of the task's ``init`` puts the object's footprint centre
    uniformly in the region with a yaw drawn from the region's range, resting on the
    surface; a draw that comes closer than ``CLEARANCE`` to an object already placed is
    redrawn, and when an object finds no room the whole scene is drawn again.
    """
    for _ in range(restarts):
        placed = _try_placements(task, layout, rng)
        if placed is not None:
            return placed
    raise PlacementError(
        f"no overlap-free placement for task {task.name!r} in {restarts} attempts: "
        f"the regions of scene {layout.name} are too small for its objects"
    )


def _try_placements(task: TaskSpec, layout: SceneLayout, rng: np.random.Generator, max_draws: int = 50):
    placed: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    circles: list[tuple[np.ndarray, float]] = []
    for head, instance, region_name, *_ in task.init:
        if head != "On" or instance not in task.objects:
            continue
        region = layout.regions.get(region_name)
        if region is None:
            raise PlacementError(
                f"task {task.name!r} places {instance!r} in region {region_name!r}, which scene "
                f"{layout.name} does not define; its regions: {', '.join(sorted(layout.regions))}"
            )
        model = get_object(task.objects[instance])
        radius = model.footprint_radius
        for _ in range(max_draws):
            xy = np.asarray(region.center) + rng.uniform(-1, 1, 2) * np.asarray(region.half_size)
            if all(np.linalg.norm(xy - c) >= radius + r + CLEARANCE for c, r in circles):
                break
        else:
            return None
        yaw = rng.uniform(*region.yaw_range)
        position = np.array([xy[0], xy[1], model.half_extents[2] + 0.001])
        placed[instance] = (position, yaw_quat(yaw))
        circles.append((xy, radius))
    missing = set(task.objects) - set(placed)
    if missing:
        raise PlacementError(f"task {task.name!r} gives no initial region for {sorted(missing)}")
    return placed
