"""Procedural object library: every prop is built from MuJoCo primitives.

Each :class:`ObjectModel` adds its geoms to a free-jointed body whose frame sits at the
centre of the object's bounding box (so ``obs["objects"][name][:3]`` is the object's
middle), and records what the rest of the suite needs: half extents for placement,
mass, and the named regions of containers (in the object's frame).

Sizes are real-world (metres), masses in kilograms. Colours follow the products so an
object can be named from a 224 px view.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from vlcp_gym.errors import VLCPError

Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class Region:
    """An axis-aligned box in a parent frame: ``center`` and ``half_size`` (m)."""

    center: tuple[float, float, float]
    half_size: tuple[float, float, float]

    def contains(self, point_local: np.ndarray) -> bool:
        x, y, z = point_local  # scalar arithmetic: this runs every env step
        (cx, cy, cz), (hx, hy, hz) = self.center, self.half_size
        return abs(x - cx) <= hx and abs(y - cy) <= hy and abs(z - cz) <= hz


@dataclass(frozen=True)
class ObjectModel:
    """A prop that can be instantiated in a scene.

    Attributes:
        category: the LIBERO object category (``"alphabet_soup"``).
        half_extents: half size of the bounding box (m), in the object frame.
        mass: total mass (kg).
        build: adds the geoms to a body; called with the body and the instance name.
        regions: named regions of a container, e.g. ``"contain_region"``.
        round_radius: the radius of a round object (bowl, plate), else ``None``.
    """

    category: str
    half_extents: tuple[float, float, float]
    mass: float
    build: Callable[[mujoco.MjsBody, str], None]
    regions: dict[str, Region] = field(default_factory=dict)
    round_radius: float | None = None


def _collect() -> dict[str, ObjectModel]:
    from vlcp_gym.objects import groceries, kitchenware, stationery, tableware

    models = [*groceries.MODELS, *tableware.MODELS, *kitchenware.MODELS, *stationery.MODELS]
    return {m.category: m for m in models}


class UnknownObjectError(VLCPError, KeyError):
    """An object category that the library does not have."""


_OBJECTS: dict[str, ObjectModel] = {}


def all_objects() -> dict[str, ObjectModel]:
    """Category -> model, for every object of the library."""
    if not _OBJECTS:
        _OBJECTS.update(_collect())
    return _OBJECTS


def get_object(category: str) -> ObjectModel:
    try:
        return all_objects()[category]
    except KeyError:
        raise UnknownObjectError(
            f"{category!r} is not in the object library; known: {', '.join(sorted(all_objects()))}"
        ) from None
