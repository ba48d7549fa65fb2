"""KITCHEN_SCENE1..10: kitchenware on the kitchen table beside cabinets and appliances.

Fixtures stand at fixed poses (their ``kitchen_table_<fixture>_init_region`` is that
point); objects are drawn in small rectangles named as the tasks name them. "Left" is
the robot's left (+y), "front" is toward the robot (-x). Cabinets stand at the robot's
left facing -y, so that the fixed cameras see their drawers; microwaves stand at its
left-back facing its base (the cameras see the door at an angle, and an arm reaching into
the oven stretches straight out); the other fixtures face the robot.
"""

from __future__ import annotations

import numpy as np

from vlcp_gym.fixtures import FixturePose, get_fixture
from vlcp_gym.objects import Region
from vlcp_gym.scene import SceneLayout, SurfaceRegion, table_layout

R = SurfaceRegion
TABLE = "kitchen_table"
TABLE_RGBA = (0.62, 0.5, 0.38, 1.0)
WALL_RGBA = (0.84, 0.86, 0.84, 1.0)
SMALL = (0.025, 0.025)


def _layout(
    name: str,
    fixtures: dict[str, FixturePose],
    regions: dict[str, SurfaceRegion],
    init_regions: dict[str, Region] | None = None,
) -> SceneLayout:
    return table_layout(name, TABLE, regions, TABLE_RGBA, WALL_RGBA, fixtures, init_regions)


F = FixturePose


def _front_of_top(category: str) -> Region:
    """The front part of a fixture's top (toward the robot), where a bowl starts on it."""
    top = get_fixture(category).regions["top_side"]
    hx = get_fixture(category).half_extents[0]
    return Region((-hx + 0.1, 0.0, top.center[2]), (0.1, 0.1, top.half_size[2]))


FACING_RIGHT = np.pi / 2
"""Yaw of a fixture at the robot's left (+y) whose front faces -y: the side camera sees its
drawers and door head on, the front camera from the side."""
CABINET = (-0.05, 0.45)
"""A cabinet at the robot's left; its drawers pull out toward -y, to y ~ 0.07."""
MICROWAVE = (0.08, 0.34)
"""A microwave at the robot's left-back; its door hinges on the robot's side."""
MICROWAVE_YAW = 0.5
"""The microwave's front faces the robot's base (give or take): an arm reaching into the oven
stretches straight out, its forearm clear of the open door and the top; both fixed cameras
see the door at an angle."""
FRYPAN_YAW = (np.pi - 0.4, np.pi + 0.4)
"""The pan's handle points toward the robot, give or take 23 degrees."""

KITCHEN_SCENE1 = _layout(
    "KITCHEN_SCENE1",
    {"wooden_cabinet_1": F("wooden_cabinet", CABINET, FACING_RIGHT)},
    {
        "akita_black_bowl_init": R((0.05, -0.12), SMALL),
        "plate_init": R((-0.05, -0.33), SMALL),
    },
)
KITCHEN_SCENE2 = _layout(
    "KITCHEN_SCENE2",
    {"wooden_cabinet_1": F("wooden_cabinet", CABINET, FACING_RIGHT)},
    {
        "akita_black_bowl_front_init": R((-0.17, -0.1), (0.015, 0.015)),
        "akita_black_bowl_middle_init": R((0.02, -0.2), (0.015, 0.015)),
        "akita_black_bowl_back_init": R((0.21, -0.1), (0.015, 0.015)),
        "plate_init": R((-0.12, -0.4), (0.015, 0.015)),
    },
)
KITCHEN_SCENE3 = _layout(
    "KITCHEN_SCENE3",
    {"flat_stove_1": F("flat_stove", (0.1, -0.16))},
    {
        "frypan_init": R((-0.12, 0.26), (0.02, 0.02), yaw_range=FRYPAN_YAW),
        "moka_pot_init": R((0.12, 0.1), SMALL),
    },
)
KITCHEN_SCENE4 = _layout(
    "KITCHEN_SCENE4",
    {
        "white_cabinet_1": F("white_cabinet", CABINET, FACING_RIGHT),
        "wine_rack_1": F("wine_rack", (0.12, -0.28)),
    },
    {
        "akita_black_bowl_init": R((-0.02, -0.12), SMALL),
        "wine_bottle_init": R((-0.16, -0.26), SMALL),
    },
)
KITCHEN_SCENE5 = _layout(
    "KITCHEN_SCENE5",
    {"white_cabinet_1": F("white_cabinet", CABINET, FACING_RIGHT)},
    {
        "akita_black_bowl_init": R((0.1, -0.12), SMALL),
        "plate_init": R((-0.14, -0.34), (0.02, 0.02)),
        "ketchup_init": R((-0.05, -0.16), (0.02, 0.02)),
    },
)
KITCHEN_SCENE6 = _layout(
    "KITCHEN_SCENE6",
    {"microwave_1": F("microwave", MICROWAVE, MICROWAVE_YAW)},
    {
        "porcelain_mug_init": R((0.08, -0.2), SMALL),
        "white_yellow_mug_init": R((-0.1, -0.32), SMALL),
        # In front of the porcelain mug's region: where "to the front of the white mug" is.
        "porcelain_mug_front": R((-0.05, -0.2), (0.05, 0.06), yaw_range=(0, 0)),
    },
)
KITCHEN_SCENE7 = _layout(
    "KITCHEN_SCENE7",
    {"microwave_1": F("microwave", MICROWAVE, MICROWAVE_YAW)},
    {
        "plate_init": R((0.0, -0.2), SMALL),
        # Right of the plate's region (-y): a bowl put beside the plate, rim to rim 3 cm apart, lands in it.
        "plate_right": R((0.0, -0.4), (0.06, 0.06), yaw_range=(0, 0)),
    },
    init_regions={"microwave_1_top_side": _front_of_top("microwave")},
)
KITCHEN_SCENE8 = _layout(
    "KITCHEN_SCENE8",
    {"flat_stove_1": F("flat_stove", (0.12, 0.06))},
    {
        "moka_pot_right_init": R((-0.06, -0.24), SMALL),
        "moka_pot_left_init": R((-0.02, 0.3), SMALL),
    },
)
KITCHEN_SCENE9 = _layout(
    "KITCHEN_SCENE9",
    {
        "flat_stove_1": F("flat_stove", (0.1, -0.31)),
        "wooden_two_layer_shelf_1": F("wooden_two_layer_shelf", (-0.2, 0.36), FACING_RIGHT),
    },
    {
        "frypan_init": R((-0.1, 0.01), (0.015, 0.01), yaw_range=(np.pi - 0.3, np.pi + 0.3)),
        "white_bowl_init": R((-0.17, -0.28), (0.015, 0.015)),
    },
)
KITCHEN_SCENE10 = _layout(
    "KITCHEN_SCENE10",
    {"wooden_cabinet_1": F("wooden_cabinet", CABINET, FACING_RIGHT)},
    {
        "akita_black_bowl_init": R((0.02, -0.3), SMALL),
        "butter_front_init": R((-0.12, -0.12), SMALL),
        "butter_back_init": R((0.12, -0.12), SMALL),
        "chocolate_pudding_init": R((-0.12, -0.32), SMALL),
    },
)

LAYOUTS = [
    KITCHEN_SCENE1,
    KITCHEN_SCENE2,
    KITCHEN_SCENE3,
    KITCHEN_SCENE4,
    KITCHEN_SCENE5,
    KITCHEN_SCENE6,
    KITCHEN_SCENE7,
    KITCHEN_SCENE8,
    KITCHEN_SCENE9,
    KITCHEN_SCENE10,
]
