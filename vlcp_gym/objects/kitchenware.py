"""Kitchenware of the kitchen scenes: the frying pan, the moka pot, the white bowl, the wine bottle.

The frying pan's handle points along its +x axis; its bounding-box centre (the body
frame) lies between the pan and the handle, so the pan's axis is ``handle/2`` behind it.
"""

from __future__ import annotations

from vlcp_gym.objects import Region
from vlcp_gym.objects.shapes import _box, _cylinder, make_model
from vlcp_gym.objects.tableware import _ring_wall, bowl

STEEL = (0.62, 0.63, 0.66, 1)
BLACK = (0.08, 0.08, 0.09, 1)


def frypan(radius, height, handle, rgba, handle_rgba):
    """A pan: a round floor, a low wall and a long flat handle on +x (``grip`` is its end)."""
    hx, h = radius + handle / 2, height / 2
    cx = -handle / 2

    def build(body, name):
        floor = 0.008
        _cylinder(body, f"{name}_floor", radius - 0.004, floor / 2, (cx, 0, -h + floor / 2), rgba)
        _ring_wall(body, name, radius - 0.01, radius, -h, height, 0.006, rgba, center=(cx, 0))
        # The handle rises slightly from the rim; it is a box the fingers close across.
        _box(
            body,
            f"{name}_handle",
            (handle / 2, 0.011, 0.008),
            (cx + radius + handle / 2 - 0.004, 0, h - 0.012),
            handle_rgba,
        )

    contain = Region((cx, 0.0, 0.0), (radius - 0.01, radius - 0.01, h + 0.02))
    return build, (hx, radius, h), {"contain_region": contain}


def moka_pot(radius, height, rgba, handle_rgba):
    """A moka pot: a wide boiler, a narrow waist, a jug with a lid and a short black handle."""
    h = height / 2
    boiler_h, waist_h = height * 0.4, height * 0.08
    jug_h = height - boiler_h - waist_h - 0.012

    def build(body, name):
        _cylinder(body, f"{name}_boiler", radius, boiler_h / 2, (0, 0, -h + boiler_h / 2), rgba)
        _cylinder(body, f"{name}_waist", radius * 0.7, waist_h / 2, (0, 0, -h + boiler_h + waist_h / 2), rgba)
        jug_z = -h + boiler_h + waist_h + jug_h / 2
        _cylinder(body, f"{name}_jug", radius * 0.75, jug_h / 2, (0, 0, jug_z), rgba)
        _cylinder(body, f"{name}_lid", radius * 0.78, 0.006, (0, 0, h - 0.006), rgba)
        _cylinder(body, f"{name}_knob", 0.008, 0.006, (0, 0, h + 0.004), handle_rgba, collide=False)
        _box(
            body,
            f"{name}_handle",
            (0.006, 0.008, jug_h * 0.4),
            (-radius * 0.75 - 0.004, 0, jug_z),
            handle_rgba,
            collide=False,
        )
        _box(body, f"{name}_spout", (0.008, 0.006, 0.006), (radius * 0.75 + 0.004, 0, h - 0.02), rgba, collide=False)

    # The handle and spout are decoration inside the symmetric bounding box.
    return build, (radius, radius, h)


def wine_bottle(radius, height, glass_rgba, label_rgba, foil_rgba):
    """A wine bottle: body, shoulder, a neck thick enough to be held by, foil over the cork.

    Its bounding box is square to the bottle's frame: the fingers close along x or y."""
    h = height / 2
    body_h, shoulder_h = height * 0.6, height * 0.08
    neck_h = height - body_h - shoulder_h

    def build(body, name):
        _cylinder(body, f"{name}_body", radius, body_h / 2, (0, 0, -h + body_h / 2), glass_rgba)
        _cylinder(
            body, f"{name}_label", radius + 0.0015, body_h * 0.22, (0, 0, -h + body_h * 0.5), label_rgba, collide=False
        )
        _cylinder(
            body, f"{name}_shoulder", radius * 0.8, shoulder_h / 2, (0, 0, -h + body_h + shoulder_h / 2), glass_rgba
        )
        _cylinder(body, f"{name}_neck", radius * 0.6, neck_h / 2, (0, 0, h - neck_h / 2), glass_rgba, collide=False)
        # A square collider in the round neck: flat faces that the fingers hold without the bottle
        # swinging about the fingers' axis (a point contact on a cylinder lets it pivot).
        grip = _box(
            body, f"{name}_neck_grip", (radius * 0.55, radius * 0.55, neck_h / 2), (0, 0, h - neck_h / 2), glass_rgba
        )
        grip.group = 3
        _cylinder(body, f"{name}_foil", radius * 0.62, neck_h * 0.2, (0, 0, h - neck_h * 0.2), foil_rgba, collide=False)

    return build, (radius, radius, h)


MODELS = [
    make_model("chefmate_8_frypan", 0.3, frypan(0.1, 0.045, 0.15, BLACK, (0.2, 0.2, 0.22, 1))),
    make_model("moka_pot", 0.4, moka_pot(0.034, 0.15, STEEL, BLACK)),
    make_model("white_bowl", 0.2, bowl(0.07, 0.045, 0.06, 0.007, 0.01, (0.96, 0.96, 0.95, 1)), round_object=True),
    make_model(
        "wine_bottle", 0.5, wine_bottle(0.034, 0.27, (0.12, 0.28, 0.14, 1), (0.92, 0.88, 0.75, 1), (0.5, 0.08, 0.12, 1))
    ),
]
