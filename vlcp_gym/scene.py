"""Scene assembly: surface, robot, cameras, lights, fixtures and props as one ``MjSpec``.

World frame: the origin is the centre of the work surface's top, ``z`` up, ``x`` away from
the robot, ``y`` to the robot's left. The robot base stands at ``ROBOT_BASE``. A scene
layout (:class:`SceneLayout`) says what the surface is and where its named placement
regions lie; the task (``tasks``) says which objects go in which region.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from vlcp_gym.fixtures import FixturePose, add_fixture
from vlcp_gym.objects import get_object
from vlcp_gym.robot import PREFIX, load_panda, xyaxes_to_quat

ROBOT_BASE = (-0.52, 0.0, 0.0)
VISUAL_PRESETS = ("fast", "high")


@dataclass(frozen=True)
class SurfaceRegion:
    """A rectangle on the work surface where objects are placed at reset (world xy, m)."""

    center: tuple[float, float]
    half_size: tuple[float, float]
    yaw_range: tuple[float, float] = (-np.pi, np.pi)


@dataclass(frozen=True)
class SceneLayout:
    """A scene: its surface, its placement regions and its colours.

    Attributes:
        name: the LIBERO scene name (``FLOOR``, ``LIVING_ROOM_SCENE1``...).
        surface: ``"floor"`` (objects on the floor) or ``"table"``.
        regions: region name (as in a task's ``init``) -> rectangle.
        surface_rgba: colour of the surface the objects rest on.
    """

    name: str
    surface: str
    regions: dict[str, SurfaceRegion]
    surface_rgba: tuple[float, float, float, float] = (0.55, 0.42, 0.3, 1.0)
    wall_rgba: tuple[float, float, float, float] = (0.82, 0.8, 0.74, 1.0)
    placed_fixtures: dict[str, FixturePose] = field(default_factory=dict)
    """Fixture instance -> category and pose, for fixtures built into the scene (cabinets...)."""
    exact_footprints: bool = False
    """Whether the placement sampler keeps round objects apart by their radius (else by the
    circle around their bounding box)."""
    init_regions: dict = field(default_factory=dict)
    """``<fixture>_<key>`` -> a :class:`~vlcp_gym.objects.Region` in the frame of the body that
    carries the region, which the sampler uses instead of the fixture's own at reset (the
    part of a large top nearer the robot, the front of a drawer)."""


def table_layout(
    name: str,
    table: str,
    regions: dict[str, SurfaceRegion],
    table_rgba: tuple[float, float, float, float],
    wall_rgba: tuple[float, float, float, float],
    fixtures: dict[str, FixturePose] | None = None,
    init_regions: dict | None = None,
) -> SceneLayout:
    """A scene on the table fixture ``table``: each of ``regions`` is named ``<table>_<key>_region``
    (as the tasks name them), and each placed fixture's ``<table>_<category>_init_region`` is the
    point of its fixed pose."""
    all_regions = {f"{table}_{key}_region": region for key, region in regions.items()}
    for pose in (fixtures or {}).values():
        all_regions[f"{table}_{pose.category}_init_region"] = SurfaceRegion(
            pose.xy, (0.0, 0.0), yaw_range=(pose.yaw, pose.yaw)
        )
    return SceneLayout(
        name=name,
        surface="table",
        regions=all_regions,
        surface_rgba=table_rgba,
        wall_rgba=wall_rgba,
        placed_fixtures=dict(fixtures or {}),
        init_regions=init_regions or {},
    )


def look_at(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Quaternion of a camera at ``pos`` looking at ``target`` with the image upright."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return xyaxes_to_quat(right, np.cross(right, forward))


def _add_fixed_cameras(world: mujoco.MjsBody) -> None:
    # Front view facing the robot (LIBERO's agentview, upright) and a view from its right.
    for name, pos, target in [
        ("agentview", (0.78, 0.0, 0.72), (-0.14, 0.0, 0.1)),
        ("sideview", (0.05, -0.88, 0.62), (-0.08, 0.0, 0.1)),
    ]:
        world.add_camera(name=name, pos=list(pos), quat=look_at(pos, target), fovy=50)


def _add_lights(world: mujoco.MjsBody, visuals: str) -> None:
    world.add_light(
        name="key",
        pos=[0.3, -0.3, 2.0],
        dir=[-0.15, 0.15, -1],
        diffuse=[0.65, 0.65, 0.62],
        specular=[0.1, 0.1, 0.1],
        castshadow=visuals == "high",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    world.add_light(
        name="fill",
        pos=[-0.5, 0.6, 1.5],
        dir=[0.3, -0.4, -1],
        diffuse=[0.3, 0.3, 0.3],
        specular=[0, 0, 0],
        castshadow=False,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )


def _add_surface(spec: mujoco.MjSpec, layout: SceneLayout) -> None:
    world = spec.worldbody
    spec.add_texture(
        name="surface_grain",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=256,
        height=256,
        rgb1=layout.surface_rgba[:3],
        rgb2=[c * 0.9 for c in layout.surface_rgba[:3]],
    )
    spec.add_material(name="surface", textures=["", "surface_grain"], texrepeat=[8, 8], texuniform=True)
    if layout.surface == "floor":
        world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], material="surface")
    else:
        world.add_geom(
            name="ground",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[3, 3, 0.1],
            pos=[0, 0, -0.78],
            rgba=[0.35, 0.33, 0.3, 1],
        )
        world.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.45, 0.6, 0.025],
            pos=[0.05, 0, -0.025],
            material="surface",
        )
        for sx in (-1, 1):
            for sy in (-1, 1):
                world.add_geom(
                    name=f"table_leg_{sx:+d}{sy:+d}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.025, 0.025, 0.375],
                    pos=[0.05 + sx * 0.4, sy * 0.55, -0.425],
                    rgba=[0.3, 0.22, 0.15, 1],
                )
    # A back wall behind the robot gives the front view a plain background.
    walls = [("back_wall", (-1.2, 0, 0.4), (0.02, 2.0, 1.2)), ("side_wall", (0, 1.6, 0.4), (2.0, 0.02, 1.2))]
    for name, pos, size in walls:
        world.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(size),
            pos=list(pos),
            rgba=list(layout.wall_rgba),
            contype=0,
            conaffinity=0,
        )
    # The robot's mount: a dark pedestal top it stands on.
    world.add_geom(
        name="robot_mount",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.11, 0.01, 0],
        pos=[ROBOT_BASE[0], ROBOT_BASE[1], 0.005],
        rgba=[0.2, 0.2, 0.22, 1],
        contype=0,
        conaffinity=0,
    )


def build_scene(layout: SceneLayout, objects: dict[str, str], visuals: str = "fast") -> mujoco.MjSpec:
    """Compose the scene: ``objects`` maps instance names to object categories.

    Every prop is a free-jointed child of the worldbody named after its instance; its
    pose at reset is set later by the placement sampler.
    """
    if visuals not in VISUAL_PRESETS:
        raise ValueError(f"visuals={visuals!r}; expected one of {VISUAL_PRESETS}")
    spec = mujoco.MjSpec()
    spec.modelname = layout.name.lower()
    spec.compiler.degree = False
    spec.option.timestep = 0.005
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.offsamples = 4 if visuals == "high" else 0
    spec.visual.quality.shadowsize = 2048 if visuals == "high" else 0  # "fast" casts no shadow: no 16 MB map
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.visual.map.znear = 0.01
    spec.stat.extent = 1.5
    spec.stat.center = [0, 0, 0.2]

    _add_surface(spec, layout)
    _add_lights(spec.worldbody, visuals)
    _add_fixed_cameras(spec.worldbody)
    robot = load_panda(visuals)
    robot.option.timestep = spec.option.timestep  # identical settings: no attach conflict
    spec.nuser_actuator = robot.nuser_actuator
    spec.attach(robot, frame=spec.worldbody.add_frame(pos=list(ROBOT_BASE)), prefix=PREFIX)

    for instance, pose in layout.placed_fixtures.items():
        add_fixture(spec.worldbody, instance, pose)
    for i, (instance, category) in enumerate(objects.items()):
        model = get_object(category)
        body = spec.worldbody.add_body(name=instance, pos=[0.0, 0.0, -1.0 - i])  # placed at reset
        body.add_freejoint(name=f"{instance}_joint")
        model.build(body, instance)
        _set_mass(body, model.mass)
    return spec


def _set_mass(body: mujoco.MjsBody, mass: float) -> None:
    """Give the colliding geoms of ``body`` a uniform density that totals ``mass``."""
    colliders = [g for g in body.geoms if g.contype or g.conaffinity]
    volumes = [_volume(g) for g in colliders]
    density = mass / sum(volumes)
    for geom in colliders:
        geom.density = density


def _volume(geom: mujoco.MjsGeom) -> float:
    s = geom.size
    if geom.type == mujoco.mjtGeom.mjGEOM_BOX:
        return 8 * s[0] * s[1] * s[2]
    if geom.type == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return np.pi * s[0] ** 2 * 2 * s[1]
    if geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return 4 / 3 * np.pi * s[0] ** 3
    if geom.type == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return np.pi * s[0] ** 2 * (2 * s[1] + 4 / 3 * s[0])
    raise ValueError(f"no volume formula for geom type {geom.type}")
