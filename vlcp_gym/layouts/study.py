"""STUDY_SCENE1..4: books and mugs on the study table, with the desk caddy or the shelf.

Region names are the tasks' full names (``study_table_<what>_region``) on the
``study_table`` fixture, whose top is the work surface. "Left" is the robot's left (+y),
"front" is toward the robot (-x). The desk caddy stands with its front compartment toward
the robot; ``desk_caddy_right_region`` lies beside its right (-y) wall, so a mug put
beside the caddy lands in it. In scene 3 the book starts in front of the caddy's left
end (``desk_caddy_front_left_contain_region``). The shelf of scene 4 stands at the
robot's left-back with its open front toward the robot's base.
"""

from __future__ import annotations

import numpy as np

from vlcp_gym.fixtures import FixturePose, get_fixture
from vlcp_gym.scene import SceneLayout, SurfaceRegion, table_layout

R = SurfaceRegion
F = FixturePose
TABLE = "study_table"
TABLE_RGBA = (0.5, 0.34, 0.22, 1.0)
WALL_RGBA = (0.78, 0.82, 0.86, 1.0)
SMALL = (0.025, 0.025)
BOOK_YAW = (-np.pi / 2, -np.pi / 4)
"""LIBERO's yaw range for a book at reset."""
CADDY = (0.06, 0.1)
"""The caddy's centre; it spans 0.39 m along x and 0.28 m along y."""
SHELF = (-0.1, 0.41)
SHELF_YAW = 0.75
"""The shelf stands at the robot's left-back with its open front toward the robot's base:
the arm reaching into a layer stretches straight out."""


def _layout(name: str, fixtures: dict[str, FixturePose], regions: dict[str, SurfaceRegion]) -> SceneLayout:
    return table_layout(name, TABLE, regions, TABLE_RGBA, WALL_RGBA, fixtures)


def _caddy_right() -> SurfaceRegion:
    hy = get_fixture("desk_caddy").half_extents[1]
    return R((CADDY[0] - 0.04, CADDY[1] - hy - 0.075), (0.07, 0.05), yaw_range=(0.0, 0.0))


CADDY_FIXTURE = {"desk_caddy_1": F("desk_caddy", CADDY)}

STUDY_SCENE1 = _layout(
    "STUDY_SCENE1",
    CADDY_FIXTURE,
    {
        "black_book_init": R((-0.16, -0.24), (0.02, 0.02), yaw_range=BOOK_YAW),
        "white_yellow_mug_init": R((0.12, -0.3), SMALL),
        "desk_caddy_right": _caddy_right(),
    },
)
STUDY_SCENE2 = _layout(
    "STUDY_SCENE2",
    CADDY_FIXTURE,
    {
        "black_book_init": R((-0.16, -0.24), (0.02, 0.02), yaw_range=BOOK_YAW),
        "red_coffee_mug_init": R((0.12, -0.3), SMALL),
        "desk_caddy_right": _caddy_right(),
    },
)
STUDY_SCENE3 = _layout(
    "STUDY_SCENE3",
    CADDY_FIXTURE,
    {
        # In front of the caddy's left end, where the book lies at reset.
        "desk_caddy_front_left_contain": R((-0.22, 0.2), (0.015, 0.02), yaw_range=(-0.3, 0.3)),
        "porcelain_mug_init": R((-0.08, -0.3), SMALL),
        "red_coffee_mug_init": R((0.12, -0.3), SMALL),
        "desk_caddy_right": _caddy_right(),
    },
)
STUDY_SCENE4 = _layout(
    "STUDY_SCENE4",
    {
        "wooden_two_layer_shelf_1": F("wooden_two_layer_shelf", SHELF, SHELF_YAW),
    },
    {
        "yellow_book_left_init": R((-0.1, 0.05), (0.02, 0.02), yaw_range=BOOK_YAW),
        "black_book_init": R((0.1, -0.1), (0.02, 0.02), yaw_range=BOOK_YAW),
        "yellow_book_right_init": R((0.08, -0.26), (0.02, 0.02), yaw_range=BOOK_YAW),
    },
)

LAYOUTS = [STUDY_SCENE1, STUDY_SCENE2, STUDY_SCENE3, STUDY_SCENE4]
