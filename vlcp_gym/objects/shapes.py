"""Geom helpers and parametric shapes (cans, bottles, cartons, boxes, open containers).

A shape function returns ``(build, half_extents)`` or, for containers,
``(build, half_extents, regions)``; :func:`make_model` turns that into an ObjectModel.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco

from vlcp_gym.objects import ObjectModel, Region

Build = Callable[[mujoco.MjsBody, str], None]
"""Adds an object's geoms to its body: ``build(body, instance name)``."""
Shape = tuple[Build, tuple[float, float, float]] | tuple[Build, tuple[float, float, float], dict[str, Region]]
"""What a shape function returns: ``(build, half_extents)`` or ``(build, half_extents, regions)``."""


# ---------------------------------------------------------------- geom helpers
def _geom(body, name, gtype, size, pos=(0, 0, 0), rgba=(1, 1, 1, 1), quat=None, collide=True, **kw):
    geom = body.add_geom(
        name=name,
        type=gtype,
        size=list(size) + [0.0] * (3 - len(size)),
        pos=list(pos),
        rgba=list(rgba),
        **kw,
    )
    if quat is not None:
        geom.quat = list(quat)
    if not collide:  # decoration: rendered, massless, no contacts
        geom.contype = geom.conaffinity = 0
        geom.density = 0
        geom.group = 1
    return geom


def _box(body, name, half, pos=(0, 0, 0), rgba=(1, 1, 1, 1), **kw):
    return _geom(body, name, mujoco.mjtGeom.mjGEOM_BOX, half, pos, rgba, **kw)


def _cylinder(body, name, radius, half_height, pos=(0, 0, 0), rgba=(1, 1, 1, 1), **kw):
    return _geom(body, name, mujoco.mjtGeom.mjGEOM_CYLINDER, (radius, half_height), pos, rgba, **kw)


def _label_band(body, name, radius, half_height, z, rgba):
    """A thin decorative cylinder just outside a can or bottle: its label."""
    _cylinder(body, name, radius + 0.0015, half_height, (0, 0, z), rgba, collide=False)


# ---------------------------------------------------------------- shapes
def can(radius, height, body_rgba, label_rgba, lid_rgba=(0.75, 0.75, 0.78, 1)):
    def build(body, name):
        h = height / 2
        _cylinder(body, f"{name}_body", radius, h, rgba=body_rgba)
        _label_band(body, f"{name}_label", radius, h * 0.55, 0.0, label_rgba)
        _cylinder(body, f"{name}_lid", radius * 0.92, 0.002, (0, 0, h), lid_rgba, collide=False)

    return build, (radius, radius, height / 2)


def bottle(radius, height, body_rgba, label_rgba, cap_rgba, neck_frac=0.3):
    """A bottle: a body cylinder, a narrower neck and a cap, standing on its base."""

    def build(body, name):
        h = height / 2
        body_h = height * (1 - neck_frac)
        neck_h = height - body_h
        _cylinder(body, f"{name}_body", radius, body_h / 2, (0, 0, -h + body_h / 2), body_rgba)
        _label_band(body, f"{name}_label", radius, body_h * 0.28, -h + body_h * 0.45, label_rgba)
        _cylinder(body, f"{name}_neck", radius * 0.5, neck_h * 0.35, (0, 0, h - neck_h * 0.55), body_rgba)
        _cylinder(body, f"{name}_cap", radius * 0.55, neck_h * 0.2, (0, 0, h - neck_h * 0.2), cap_rgba)

    return build, (radius, radius, height / 2)


def carton(size, body_rgba, top_rgba, band_rgba):
    """A gable-top carton (milk, juice): a box with a coloured band and a ridge on top."""
    sx, sy, sz = (s / 2 for s in size)

    def build(body, name):
        box_h = sz * 0.85
        _box(body, f"{name}_body", (sx, sy, box_h), (0, 0, -sz + box_h), body_rgba)
        _box(
            body,
            f"{name}_band",
            (sx + 0.001, sy + 0.001, box_h * 0.3),
            (0, 0, -sz + box_h * 0.8),
            band_rgba,
            collide=False,
        )
        ridge_h = sz - box_h
        _box(body, f"{name}_top", (sx * 0.7, sy * 0.25, ridge_h), (0, 0, sz - ridge_h), top_rgba)

    return build, (sx, sy, sz)


def package(size, body_rgba, stripe_rgba):
    """A rectangular package (butter, cream cheese, pudding) with a stripe on top."""
    sx, sy, sz = (s / 2 for s in size)

    def build(body, name):
        _box(body, f"{name}_body", (sx, sy, sz), rgba=body_rgba)
        _box(body, f"{name}_stripe", (sx * 0.98, sy * 0.35, 0.001), (0, 0, sz + 0.0005), stripe_rgba, collide=False)

    return build, (sx, sy, sz)


def open_box(inner, wall, floor, rgba, rim_rgba=None, region_height=None):
    """An open-top container (basket, tray): a floor and four walls around ``inner``.

    Its ``contain_region`` rises ``region_height`` above the floor (default: 4 cm above
    the rim), so a tall object standing in a shallow tray is in it.
    """
    ix, iy, iz = (s / 2 for s in inner)
    hx, hy, hz = ix + wall, iy + wall, iz + floor / 2

    def build(body, name):
        _box(body, f"{name}_floor", (hx, hy, floor / 2), (0, 0, -hz + floor / 2), rgba)
        wall_z = floor / 2
        _box(body, f"{name}_wall_px", (wall / 2, hy, iz), (hx - wall / 2, 0, wall_z), rgba)
        _box(body, f"{name}_wall_nx", (wall / 2, hy, iz), (-hx + wall / 2, 0, wall_z), rgba)
        _box(body, f"{name}_wall_py", (ix, wall / 2, iz), (0, hy - wall / 2, wall_z), rgba)
        _box(body, f"{name}_wall_ny", (ix, wall / 2, iz), (0, -hy + wall / 2, wall_z), rgba)
        if rim_rgba is not None:
            for sign in (-1, 1):
                _box(
                    body,
                    f"{name}_rim_x{sign:+d}",
                    (wall / 2 + 0.001, hy + 0.001, 0.006),
                    (sign * (hx - wall / 2), 0, hz - 0.006),
                    rim_rgba,
                    collide=False,
                )
                _box(
                    body,
                    f"{name}_rim_y{sign:+d}",
                    (hx + 0.001, wall / 2 + 0.001, 0.006),
                    (0, sign * (hy - wall / 2), hz - 0.006),
                    rim_rgba,
                    collide=False,
                )

    # In LIBERO the contain region reaches above the rim: an object sticking out counts.
    reach = 2 * iz + 0.04 if region_height is None else region_height
    contain = Region((0.0, 0.0, -hz + floor + reach / 2), (ix, iy, reach / 2))
    return build, (hx, hy, hz), {"contain_region": contain}


def make_model(category: str, mass: float, shape: Shape, round_object: bool = False) -> ObjectModel:
    """``round_object``: the footprint is a circle of the bounding box's half width."""
    build, half, *regions = shape
    hx, hy, hz = half
    return ObjectModel(
        category,
        (float(hx), float(hy), float(hz)),
        mass,
        build,
        regions[0] if regions else {},
        float(half[0]) if round_object else None,
    )
