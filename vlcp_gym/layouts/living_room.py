"""LIVING_ROOM_SCENE1..6: groceries and tableware on the living-room table.

Region names are the task's full names (``living_room_table_<what>_region``): they are
regions of the ``living_room_table`` fixture, whose top is the work surface (z = 0).
"Left" is the robot's left (+y). In scene 6 the plate's left and right regions lie
0.17 m to either side of the plate's initial region, so a pudding put beside the plate
lands in them wherever the plate was drawn.
"""

from __future__ import annotations

from vlcp_gym.scene import SceneLayout, SurfaceRegion, table_layout

R = SurfaceRegion
TABLE = "living_room_table"
TABLE_RGBA = (0.46, 0.48, 0.5, 1.0)
WALL_RGBA = (0.86, 0.82, 0.72, 1.0)
SMALL = (0.025, 0.025)
TIDY = (-0.3, 0.3)
"""Yaw range of the containers: roughly square to the table."""


def _layout(name: str, regions: dict[str, SurfaceRegion]) -> SceneLayout:
    return table_layout(name, TABLE, regions, TABLE_RGBA, WALL_RGBA)


LIVING_ROOM_SCENE1 = _layout(
    "LIVING_ROOM_SCENE1",
    {
        "basket_init": R((0.02, -0.2), (0.02, 0.02), yaw_range=TIDY),
        "alphabet_soup_init": R((-0.1, 0.1), SMALL),
        "cream_cheese_init": R((0.12, 0.02), SMALL),
        "tomato_sauce_init": R((-0.12, 0.26), SMALL),
        "ketchup_init": R((0.1, 0.2), SMALL),
    },
)

LIVING_ROOM_SCENE2 = _layout(
    "LIVING_ROOM_SCENE2",
    {
        "basket_init": R((0.03, -0.22), (0.02, 0.02), yaw_range=TIDY),
        "alphabet_soup_init": R((-0.12, 0.02), SMALL),
        "cream_cheese_init": R((0.08, 0.03), SMALL),
        "tomato_sauce_init": R((0.2, 0.12), SMALL),
        "ketchup_init": R((0.05, 0.17), SMALL),
        "milk_init": R((-0.12, 0.2), SMALL),
        "orange_juice_init": R((0.1, 0.3), SMALL),
        "butter_init": R((0.2, -0.07), SMALL),
    },
)

LIVING_ROOM_SCENE3 = _layout(
    "LIVING_ROOM_SCENE3",
    {
        "wooden_tray_init": R((0.03, -0.2), (0.02, 0.02), yaw_range=TIDY),
        "alphabet_soup_init": R((-0.1, 0.06), SMALL),
        "cream_cheese_init": R((0.1, 0.05), SMALL),
        "tomato_sauce_init": R((-0.08, 0.24), SMALL),
        "ketchup_init": R((0.08, 0.22), SMALL),
        "butter_init": R((0.2, 0.14), SMALL),
    },
)

LIVING_ROOM_SCENE4 = _layout(
    "LIVING_ROOM_SCENE4",
    {
        "wooden_tray_init": R((0.12, 0.0), (0.02, 0.02), yaw_range=TIDY),
        "akita_black_bowl_left_init": R((-0.08, 0.2), (0.02, 0.02)),
        "akita_black_bowl_right_init": R((-0.08, -0.2), (0.02, 0.02)),
        "chocolate_pudding_init": R((-0.15, 0.0), SMALL),
        "salad_dressing_init": R((0.16, 0.25), SMALL),
    },
)

LIVING_ROOM_SCENE5 = _layout(
    "LIVING_ROOM_SCENE5",
    {
        "plate_left": R((0.06, 0.17), (0.02, 0.02)),
        "plate_right": R((0.06, -0.17), (0.02, 0.02)),
        "red_coffee_mug_init": R((-0.13, 0.08), SMALL),
        "white_yellow_mug_init": R((-0.13, -0.08), SMALL),
        "porcelain_mug_init": R((0.2, 0.0), SMALL),
    },
)

LIVING_ROOM_SCENE6 = _layout(
    "LIVING_ROOM_SCENE6",
    {
        "plate_init": R((0.05, 0.0), (0.02, 0.02)),
        "plate_left": R((0.05, 0.17), (0.06, 0.05)),
        "plate_right": R((0.05, -0.17), (0.06, 0.05)),
        "red_coffee_mug_init": R((-0.13, 0.18), SMALL),
        "porcelain_mug_init": R((-0.13, -0.18), SMALL),
        "chocolate_pudding_init": R((0.0, 0.3), SMALL),
    },
)

LAYOUTS = [
    LIVING_ROOM_SCENE1,
    LIVING_ROOM_SCENE2,
    LIVING_ROOM_SCENE3,
    LIVING_ROOM_SCENE4,
    LIVING_ROOM_SCENE5,
    LIVING_ROOM_SCENE6,
]
