"""LIBERO-Goal's and LIBERO-Spatial's tabletops: one kitchen table each.

Region names are the tasks' (``main_table_<what>``, on the ``main_table`` fixture whose
top is the work surface). "Left" is the robot's left (+y), "front" is toward the robot
(-x). The cabinet stands at the robot's left facing -y, as in the Kitchen scenes; its
drawers pull out over the table at 0.15 m and higher, so low props may stand under them.

``LIBERO_GOAL_TABLE`` is one layout for ten goals: the stove at the robot's right with
``stove_front_region`` in front of it (toward the robot), the wine rack at the back.

``LIBERO_SPATIAL_TABLE`` holds the same objects in every task; the tasks differ in which
bowl stands where, and the bowl is named by where it stands. Its regions keep those
relations true at reset: the ramekin, the "between" region and the plate in a row along
x; "next to" regions beside their object, farther from it than any other object and a
bowl's width clear of it. Footprints are the objects' own (round things by their radius),
and a bowl on the cabinet starts on the part of its top nearer the robot.
"""

from __future__ import annotations

import numpy as np

from vlcp_gym.fixtures import FixturePose, get_fixture
from vlcp_gym.objects import Region
from vlcp_gym.scene import SceneLayout, SurfaceRegion

R = SurfaceRegion
F = FixturePose
TABLE = "main_table"
TABLE_RGBA = (0.66, 0.56, 0.44, 1.0)
WALL_RGBA = (0.86, 0.85, 0.8, 1.0)
FACING_RIGHT = np.pi / 2
CABINET = (-0.05, 0.45)
TIGHT = (0.005, 0.005)
"""Half size of a spatial init region: LIBERO's are 1 cm across."""
STILL = (0.0, 0.0)


def _fixture_regions(fixtures: dict[str, FixturePose], names: dict[str, str]) -> dict[str, SurfaceRegion]:
    """A fixture's init region (``main_table_<name>``) is its fixed pose."""
    return {
        f"{TABLE}_{names[inst]}": R(pose.xy, (0.0, 0.0), yaw_range=(pose.yaw, pose.yaw))
        for inst, pose in fixtures.items()
    }


GOAL_FIXTURES = {
    "wooden_cabinet_1": F("wooden_cabinet", (-0.12, 0.44), FACING_RIGHT),
    "flat_stove_1": F("flat_stove", (0.12, -0.36)),
    "wine_rack_1": F("wine_rack", (0.16, 0.16)),
}
LIBERO_GOAL_TABLE = SceneLayout(
    name="LIBERO_GOAL_TABLE",
    surface="table",
    surface_rgba=TABLE_RGBA,
    wall_rgba=WALL_RGBA,
    placed_fixtures=GOAL_FIXTURES,
    exact_footprints=True,
    regions={
        f"{TABLE}_plate_region": R((-0.2, -0.15), (0.01, 0.01), yaw_range=STILL),
        f"{TABLE}_akita_black_bowl_region": R((-0.04, -0.02), (0.01, 0.01), yaw_range=STILL),
        f"{TABLE}_cream_cheese_region": R((0.03, 0.11), (0.01, 0.01), yaw_range=STILL),
        f"{TABLE}_wine_bottle_region": R((-0.05, -0.17), (0.01, 0.01), yaw_range=STILL),
        # In front of the stove (toward the robot), where the plate is pushed.
        f"{TABLE}_stove_front_region": R((-0.19, -0.36), (0.04, 0.04), yaw_range=STILL),
        **_fixture_regions(
            GOAL_FIXTURES,
            {"wooden_cabinet_1": "cabinet_region", "flat_stove_1": "stove_region", "wine_rack_1": "wine_rack_region"},
        ),
    },
)

SPATIAL_FIXTURES = {
    "wooden_cabinet_1": F("wooden_cabinet", CABINET, FACING_RIGHT),
    "flat_stove_1": F("flat_stove", (0.13, -0.37)),
}
_RAMEKIN, _BETWEEN, _PLATE = (-0.2, 0.04), (-0.06, 0.04), (0.12, 0.04)
_BOX = (-0.2, -0.3)


def _cabinet_top_near_robot() -> Region:
    """The corner of the cabinet's top nearest the robot (cabinet frame: the robot is at -x, +y)."""
    top = get_fixture("wooden_cabinet").regions["top_side"]
    floor = top.center[2] - top.half_size[2]
    return Region((-0.04, 0.09, floor + 0.05), (0.08, 0.08, 0.05))


def _drawer_front(key: str) -> Region:
    """The front of a drawer's inside: the part a drawer pulled out to its stop shows."""
    inside = get_fixture("wooden_cabinet").regions[key]
    front = inside.center[0] - inside.half_size[0]
    return Region((front + 0.075, 0.0, inside.center[2]), (0.075, 0.075, inside.half_size[2]))


LIBERO_SPATIAL_TABLE = SceneLayout(
    name="LIBERO_SPATIAL_TABLE",
    surface="table",
    surface_rgba=TABLE_RGBA,
    wall_rgba=WALL_RGBA,
    placed_fixtures=SPATIAL_FIXTURES,
    exact_footprints=True,
    regions={
        f"{TABLE}_ramekin_region": R(_RAMEKIN, TIGHT, yaw_range=STILL),
        f"{TABLE}_between_plate_ramekin_region": R(_BETWEEN, TIGHT, yaw_range=STILL),
        f"{TABLE}_plate_region": R(_PLATE, TIGHT, yaw_range=STILL),
        f"{TABLE}_next_to_ramekin_region": R((-0.2, -0.11), TIGHT, yaw_range=STILL),
        f"{TABLE}_next_to_plate_region": R((0.2, -0.13), TIGHT, yaw_range=STILL),
        f"{TABLE}_box_region": R(_BOX, TIGHT, yaw_range=STILL),
        f"{TABLE}_next_to_box_region": R((_BOX[0], -0.48), TIGHT, yaw_range=STILL),
        f"{TABLE}_table_center": R((0.0, -0.12), TIGHT, yaw_range=STILL),
        **_fixture_regions(SPATIAL_FIXTURES, {"wooden_cabinet_1": "cabinet_region", "flat_stove_1": "stove_region"}),
    },
    init_regions={
        "wooden_cabinet_1_top_side": _cabinet_top_near_robot(),
        "wooden_cabinet_1_top_region": _drawer_front("top_region"),
    },
)

LAYOUTS = [LIBERO_GOAL_TABLE, LIBERO_SPATIAL_TABLE]
