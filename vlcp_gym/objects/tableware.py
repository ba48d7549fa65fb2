"""Tableware: the black bowl, the three mugs, the plate, the wooden tray and the ramekin.

Bowls and mugs are hollow (a floor and a ring of wall boxes), so things go in them and
the fingers can take a bowl by its rim. A mug's handle points along its +x axis; the
object frame is the bounding-box centre, so the cup's axis lies ``handle/2`` behind it.
"""

from __future__ import annotations

import numpy as np

from vlcp_gym.objects import Region
from vlcp_gym.objects.shapes import _box, _cylinder, make_model, open_box

SEGMENTS = 16
"""Wall boxes around a round container."""


def _quat_zy(yaw: float, tilt: float) -> list[float]:
    """A turn ``yaw`` about z after a tilt ``tilt`` about y (w, x, y, z)."""
    cz, sz, cy, sy = np.cos(yaw / 2), np.sin(yaw / 2), np.cos(tilt / 2), np.sin(tilt / 2)
    return [cz * cy, -sz * sy, cz * sy, sz * cy]


def _ring_wall(body, name, r_bottom, r_top, z_bottom, height, wall, rgba, center=(0.0, 0.0)):
    """A round wall of ``SEGMENTS`` boxes from outer radius ``r_bottom`` up to ``r_top``."""
    tilt = np.arctan2(r_top - r_bottom, height)
    slant = np.hypot(r_top - r_bottom, height)
    r_mid = (r_top + r_bottom) / 2 - wall / 2 * np.cos(tilt)
    half_width = np.pi * (r_mid + wall / 2) / SEGMENTS * 1.08  # overlap: no gaps between boxes
    for k in range(SEGMENTS):
        yaw = 2 * np.pi * k / SEGMENTS
        pos = (center[0] + r_mid * np.cos(yaw), center[1] + r_mid * np.sin(yaw), z_bottom + height / 2)
        _box(body, f"{name}_wall{k}", (wall / 2, half_width, slant / 2), pos, rgba, quat=_quat_zy(yaw, tilt))


def bowl(r_top, r_bottom, height, wall, floor, rgba):
    """A bowl: a round floor and a flared wall; ``contain_region`` is its inside."""
    h = height / 2

    def build(body, name):
        _cylinder(body, f"{name}_floor", r_bottom, floor / 2, (0, 0, -h + floor / 2), rgba)
        _ring_wall(body, name, r_bottom, r_top, -h, height, wall, rgba)

    inner = r_bottom - wall
    contain = Region((0.0, 0.0, floor / 2 + 0.01), (inner, inner, h - floor / 2 + 0.01))
    return build, (r_top, r_top, h), {"contain_region": contain}


def mug(radius, height, wall, handle, rgba, band_rgba=None):
    """A mug: a hollow cup with a handle on +x; ``band_rgba`` colours its lower half."""
    hx, h = radius + handle / 2, height / 2
    cx = -handle / 2  # cup axis in the bounding-box frame

    def build(body, name):
        floor = 0.008
        _cylinder(body, f"{name}_floor", radius - 0.001, floor / 2, (cx, 0, -h + floor / 2), rgba)
        _ring_wall(body, name, radius, radius, -h, height, wall, rgba, center=(cx, 0))
        grip_x = cx + radius + handle / 2 - 0.003
        _box(body, f"{name}_handle_top", (handle / 2, 0.006, 0.004), (grip_x - 0.002, 0, h * 0.55), rgba)
        _box(body, f"{name}_handle_bottom", (handle / 2, 0.006, 0.004), (grip_x - 0.002, 0, -h * 0.45), rgba)
        _box(body, f"{name}_handle_side", (0.004, 0.006, h * 0.5 + 0.004), (hx - 0.004, 0, h * 0.05), rgba)
        if band_rgba is not None:
            _cylinder(body, f"{name}_band", radius + 0.0015, h * 0.45, (cx, 0, -h * 0.5), band_rgba, collide=False)

    contain = Region((cx, 0.0, 0.01), (radius - wall, radius - wall, h))
    return build, (hx, radius, h), {"contain_region": contain}


def plate(radius, thickness, rim_height, rgba, rim_rgba):
    """A flat plate with a low raised rim; things stand on its middle."""
    h = (thickness + rim_height) / 2

    def build(body, name):
        _cylinder(body, f"{name}_base", radius, thickness / 2, (0, 0, -h + thickness / 2), rgba)
        _ring_wall(body, name, radius * 0.88, radius, -h + thickness, rim_height, 0.012, rim_rgba)

    return build, (radius, radius, h)


def ramekin(r_top, r_bottom, height, wall, floor, rgba, rim_rgba):
    """A ramekin: a bowl with a nearly straight thick wall and a coloured glazed rim band."""
    build_bowl, half, regions = bowl(r_top, r_bottom, height, wall, floor, rgba)

    def build(body, name):
        build_bowl(body, name)
        # The glaze: a ring of thin decorative boxes over the top of the wall (the inside stays open).
        half_width = np.pi * r_top / SEGMENTS * 1.08
        for k in range(SEGMENTS):
            yaw = 2 * np.pi * k / SEGMENTS
            r = r_top - wall / 2
            _box(
                body,
                f"{name}_rim{k}",
                (wall / 2 + 0.0012, half_width, 0.004),
                (r * np.cos(yaw), r * np.sin(yaw), height / 2 - 0.003),
                rim_rgba,
                quat=_quat_zy(yaw, 0.0),
                collide=False,
            )

    return build, half, regions


WHITE = (0.95, 0.95, 0.93, 1)

MODELS = [
    make_model(
        "akita_black_bowl", 0.3, bowl(0.068, 0.045, 0.055, 0.007, 0.01, (0.07, 0.07, 0.08, 1)), round_object=True
    ),
    make_model("porcelain_mug", 0.3, mug(0.033, 0.09, 0.005, 0.018, WHITE)),
    make_model("red_coffee_mug", 0.3, mug(0.033, 0.09, 0.005, 0.018, (0.75, 0.08, 0.08, 1))),
    make_model("white_yellow_mug", 0.3, mug(0.033, 0.09, 0.005, 0.018, WHITE, band_rgba=(0.98, 0.8, 0.1, 1))),
    make_model("plate", 0.4, plate(0.1, 0.008, 0.008, WHITE, (0.82, 0.84, 0.88, 1)), round_object=True),
    # A glazed porcelain ramekin: 9 cm across, 4.5 cm tall, a thick wall and a brown glazed rim.
    make_model(
        "glazed_rim_porcelain_ramekin",
        0.25,
        ramekin(0.045, 0.04, 0.045, 0.009, 0.01, WHITE, (0.45, 0.25, 0.12, 1)),
        round_object=True,
    ),
    make_model(
        "wooden_tray",
        0.5,
        open_box((0.27, 0.2, 0.025), 0.01, 0.01, (0.8, 0.62, 0.38, 1), (0.6, 0.42, 0.22, 1), region_height=0.12),
    ),
]
