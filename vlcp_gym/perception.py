"""What the observation reveals of the world: the ``perception=`` option of ``VLCPEnv``.

==================  ===========================================================================
``privileged``      exact object poses and extents, fixture joints, fixture sites, goal regions
``noisy``           the same keys as a perception stack would report them (:class:`NoiseModel`)
``vision``          no object, fixture or owner-region numbers: per camera RGB, metric depth,
                    intrinsics and the camera's pose in the world frame
``vision+masks``    ``vision`` plus per-instance segmentation masks by instance name
==================  ===========================================================================

Proprioception (joints, servo targets, gripper, tool centre, Jacobians) and images are
truthful in every mode. The truth stays inside the env: predicates and
``VLCPEnv.privileged_state()`` (for traces and the privileged expert), never ``obs``.

**The noise model** (``noisy``; defaults are the module constants below, each overridable
through ``VLCPEnv(perception_noise=NoiseModel(...))``):

* per object and episode a bias: position ``N(0, NOISE_POSITION_BIAS)`` per axis (x, y
  0.012 m: a mean horizontal error of 1.5 cm; z 0.004 m), yaw ``N(0, NOISE_YAW_BIAS)``
  (5 deg, about the world's z axis) and each extent scaled by ``1 + N(0, NOISE_EXTENT_BIAS)``
  (10%, clipped to +-25%); extents stay constant through the episode;
* every step a jitter on top: ``N(0, NOISE_POSITION_JITTER)`` (2 mm) per axis and
  ``N(0, NOISE_YAW_JITTER)`` (1 deg) in yaw;
* a fixture (cabinet, stove...) gets a rigid bias of the same size (position, and yaw
  about its own centre) that moves all of its ``fixture_sites`` and regions together,
  plus the per-step position jitter on each point; its joint positions (``fixtures``) get
  ``N(0, NOISE_SLIDE_BIAS)`` (1 cm, drawers) or ``N(0, NOISE_HINGE_BIAS)`` (5 deg, doors and
  knobs) per episode plus ``NOISE_SLIDE_JITTER`` / ``NOISE_HINGE_JITTER`` per step, and may
  read slightly below 0;
* a region owned by an object moves and scales with the object's reported pose and
  extents; the scene's own surface regions (``kitchen_table_plate_right_region``) are
  task geometry fixed in the world and stay exact.

The draws come from a generator seeded by the reset seed (a different stream from the
placements, so the same seed gives the same true scene in every mode): an episode is
reproducible, and each seed has its own biases.
"""

from __future__ import annotations

import difflib
import string
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from vlcp_gym.errors import VLCPError
from vlcp_gym.fixtures import PlacedFixture
from vlcp_gym.fixtures.furniture import FIN_GRASP
from vlcp_gym.placement import split_region
from vlcp_gym.rendering import CameraRenderer

if TYPE_CHECKING:  # env.py imports this module
    from vlcp_gym.env import VLCPEnv

PERCEPTION_MODES = ("privileged", "noisy", "vision", "vision+masks")
VISION_MODES = ("vision", "vision+masks")
NOISE_SEED_STREAM = 17
"""Mixed with the reset seed to seed the noise generator (placements use the seed alone)."""

NOISE_POSITION_BIAS = (0.012, 0.012, 0.004)
NOISE_YAW_BIAS = float(np.deg2rad(5.0))
NOISE_EXTENT_BIAS = 0.10
NOISE_EXTENT_CLIP = 0.25
NOISE_POSITION_JITTER = 0.002
NOISE_YAW_JITTER = float(np.deg2rad(1.0))
NOISE_SLIDE_BIAS = 0.01
NOISE_HINGE_BIAS = float(np.deg2rad(5.0))
NOISE_SLIDE_JITTER = 0.002
NOISE_HINGE_JITTER = float(np.deg2rad(1.0))


class UnknownPerceptionError(VLCPError, ValueError):
    """``perception=`` names no mode of the suite."""


def check_perception(mode: str, noise=None) -> str:
    """``mode`` if it is a perception mode (and ``noise`` is only given with ``noisy``)."""
    if mode not in PERCEPTION_MODES:
        close = difflib.get_close_matches(str(mode), PERCEPTION_MODES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownPerceptionError(f"perception={mode!r} is not a mode; modes: {', '.join(PERCEPTION_MODES)}{hint}")
    if noise is not None and mode != "noisy":
        raise ValueError(f"perception_noise is for perception='noisy'; got perception={mode!r}")
    return mode


def check_camera_options(cameras, size, known) -> tuple[tuple[str, ...], tuple[int, int]]:
    """Validated ``(obs_cameras, obs_image_size)``."""
    cameras = tuple(cameras)
    if not cameras or any(c not in known for c in cameras):
        raise ValueError(f"obs_cameras={cameras!r}: name one or more of {', '.join(known)}")
    size = tuple(int(v) for v in size)
    if len(size) != 2 or not 1 <= min(size) <= max(size) <= 1024:
        raise ValueError(f"obs_image_size={size!r}: (width, height), each 1 to 1024 pixels")
    return cameras, size


@dataclass(frozen=True)
class NoiseModel:
    """Standard deviations of the ``noisy`` mode (m, rad, relative); see the module doc."""

    position_bias: tuple[float, float, float] = NOISE_POSITION_BIAS
    yaw_bias: float = NOISE_YAW_BIAS
    extent_bias: float = NOISE_EXTENT_BIAS
    extent_clip: float = NOISE_EXTENT_CLIP
    position_jitter: float = NOISE_POSITION_JITTER
    yaw_jitter: float = NOISE_YAW_JITTER
    slide_bias: float = NOISE_SLIDE_BIAS
    hinge_bias: float = NOISE_HINGE_BIAS
    slide_jitter: float = NOISE_SLIDE_JITTER
    hinge_jitter: float = NOISE_HINGE_JITTER

    def __post_init__(self):
        pos = tuple(float(v) for v in np.broadcast_to(np.asarray(self.position_bias, float), 3))
        object.__setattr__(self, "position_bias", pos)
        for f in fields(self):
            values = np.atleast_1d(np.asarray(getattr(self, f.name), float))
            if not (np.isfinite(values).all() and (values >= 0).all()):
                raise ValueError(f"NoiseModel.{f.name}={getattr(self, f.name)!r}: must be finite and >= 0")
        if self.extent_clip >= 1:
            raise ValueError(f"NoiseModel.extent_clip={self.extent_clip!r}: must be < 1 (extents stay positive)")

    @classmethod
    def coerce(cls, value: NoiseModel | dict | None) -> NoiseModel:
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            unknown = set(value) - {f.name for f in fields(cls)}
            if unknown:
                raise ValueError(
                    f"perception_noise: unknown field(s) {sorted(unknown)}; "
                    f"fields: {', '.join(f.name for f in fields(cls))}"
                )
            return cls(**value)
        raise TypeError(f"perception_noise must be a NoiseModel or a dict; got {type(value).__name__}")


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(n,) yaws -> (n, 4) quaternions about the world z axis."""
    half = 0.5 * np.asarray(yaw, float)
    quat = np.zeros((half.size, 4))
    quat[:, 0], quat[:, 3] = np.cos(half), np.sin(half)
    return quat


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (n, 4) quaternions."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def _yaw_rot(yaw: np.ndarray) -> np.ndarray:
    """(n,) yaws -> (n, 3, 3) rotations about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((np.size(yaw), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    return rot


# --------------------------------------------------------------------------- goal regions
@dataclass(frozen=True)
class RegionRef:
    """A region that a goal names: its box in the frame of ``body`` (-1: the world)."""

    name: str
    owner: str
    """Object or fixture instance that carries it; ``""`` for a region of the scene's surface."""
    body: int
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]


class GoalRegions:
    """Every region named by a goal predicate, as ``regions`` rows in the world frame.

    A row is 10 numbers: centre (3, m, world), half size (3, m, along the region frame's
    axes) and the region frame's orientation (4, w x y z): the owner's body frame (a
    drawer's inside rides on the drawer); a region of the scene's surface is a flat
    rectangle on the work surface (z = 0, half height 0, identity orientation).
    """

    def __init__(self, task, layout, models: dict, model: mujoco.MjModel):
        refs: dict[str, RegionRef] = {}
        for predicate in task.goal:
            for arg in predicate[1:]:
                ref = self._resolve(arg, layout, models, model)
                if ref is not None:
                    refs.setdefault(arg, ref)
        self.refs = list(refs.values())
        self.names = [r.name for r in self.refs]
        self._welded = {r.name for r in self.refs if r.body >= 0 and model.body_weldid[r.body] == 0}
        # (name, body or -1 once the row is fixed, centre in the body frame, row template)
        self._items = [
            (r.name, r.body, np.array(r.center), np.array([*r.center, *r.half_size, 1.0, 0.0, 0.0, 0.0]))
            for r in self.refs
        ]

    @staticmethod
    def _resolve(name: str, layout, models: dict, model: mujoco.MjModel) -> RegionRef | None:
        if name in layout.regions:
            region = layout.regions[name]
            return RegionRef(name, "", -1, (*region.center, 0.0), (*region.half_size, 0.0))
        owner, key = split_region(name, models)
        if not owner or key not in models[owner].regions:
            return None
        region = models[owner].regions[key]
        body = getattr(models[owner], "region_bodies", {}).get(key, owner)
        return RegionRef(name, owner, model.body(body).id, tuple(region.center), tuple(region.half_size))

    def space(self) -> dict[str, spaces.Dict]:
        box = spaces.Box(-np.inf, np.inf, (10,), np.float64)
        return {"regions": spaces.Dict({n: box for n in self.names})} if self.names else {}

    def settle(self, data: mujoco.MjData) -> None:
        """Fix the rows of regions on bodies welded to the world (after the first forward pass)."""
        items = []
        for name, body, center, row in self._items:
            if name in self._welded and body >= 0:
                row, body = self._row(data, body, center, row), -1
            items.append((name, body, center, row))
        self._items = items

    @staticmethod
    def _row(data, body, center, template) -> np.ndarray:
        row = template.copy()
        mujoco.mju_mulMatVec3(row[:3], data.xmat[body], center)
        row[:3] += data.xpos[body]
        row[6:] = data.xquat[body]
        return row

    def rows(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """``{name: (10,)}`` of the true regions now (fresh arrays)."""
        return {
            name: row.copy() if body < 0 else self._row(data, body, center, row)
            for name, body, center, row in self._items
        }


# --------------------------------------------------------------------------- fixture geometry
_NAME_CHARS = string.ascii_letters + string.digits + "_"


def fixture_geometry(placed: dict[str, PlacedFixture], robot_base) -> dict[str, Any]:
    """The constant geometry keys of a privileged observation: ``robot_base``,
    ``fixture_extents``, ``fixture_parts`` and ``fixture_regions`` (see
    :class:`~vlcp_gym.env.VLCPEnv`); :func:`fresh` copies them for each step."""

    def const(*values) -> np.ndarray:
        return np.array(values, dtype=np.float64)

    parts, regions = {}, {}
    for inst, fixture in placed.items():
        model = fixture.model
        for part in model.parts:
            joint = f"{inst}_{part.name}"
            parts[joint] = {
                "kind": part.kind,
                "range": const(0.0, part.travel),
                "open_at": const(part.open_at),
                "closed_at": const(part.closed_at),
                "handle_reach": const(FIN_GRASP if part.kind != "knob" else 0.0),
            }
        regions.update({f"{inst}_{key}": f"{inst}_{name}" for key, name in model.region_parts.items()})
    out: dict[str, Any] = {"robot_base": const(*robot_base)}
    if placed:  # (Gymnasium rejects an empty ``Dict`` space)
        out["fixture_extents"] = {inst: const(*f.model.half_extents) for inst, f in placed.items()}
    if parts:
        out["fixture_parts"] = parts
    if regions:
        out["fixture_regions"] = regions
    return out


def fresh(value: Any) -> Any:
    """A copy of nested dicts of arrays (strings shared): an observation owns its data."""
    if isinstance(value, dict):
        return {k: fresh(v) for k, v in value.items()}
    return value.copy() if isinstance(value, np.ndarray) else value


def fixture_geometry_spaces(geometry: dict[str, Any]) -> dict[str, spaces.Space[Any]]:
    """The spaces of :func:`fixture_geometry`'s keys (none for an empty ``Dict``)."""
    box = lambda shape: spaces.Box(-np.inf, np.inf, shape, np.float64)  # noqa: E731
    name = spaces.Text(128, min_length=1, charset=_NAME_CHARS)
    part = {"kind": name, "range": box((2,)), "open_at": box((1,)), "closed_at": box((1,)), "handle_reach": box((1,))}
    out: dict[str, spaces.Space[Any]] = {"robot_base": box((3,))}
    if "fixture_extents" in geometry:
        out["fixture_extents"] = spaces.Dict({k: box((3,)) for k in geometry["fixture_extents"]})
    if "fixture_parts" in geometry:
        out["fixture_parts"] = spaces.Dict({j: spaces.Dict(part) for j in geometry["fixture_parts"]})
    if "fixture_regions" in geometry:
        out["fixture_regions"] = spaces.Dict({r: name for r in geometry["fixture_regions"]})
    return out


# --------------------------------------------------------------------------- noisy poses
class NoisyPerception:
    """Per-episode biases and per-step jitter applied to the privileged world keys.

    Args:
        noise: the standard deviations.
        objects: object instance names (the ``objects`` keys), in order.
        fixture_joints: ``fixtures`` keys with whether each is a slide (drawer).
        fixture_sites: ``fixture_sites`` keys with the fixture instance of each.
        fixture_centres: fixture instance -> (3,) world position of its body (yaw centre).
        regions: the goal regions (their owners decide how each moves).
    """

    def __init__(
        self,
        noise: NoiseModel,
        objects: list[str],
        fixture_joints: dict[str, bool],
        fixture_sites: dict[str, str],
        fixture_centres: dict[str, np.ndarray],
        regions: list[RegionRef],
    ):
        self.noise = noise
        self.objects = list(objects)
        self.joints = list(fixture_joints)
        self._slide = np.array([fixture_joints[j] for j in self.joints], dtype=bool)
        self.fixtures = list(fixture_centres)
        self._centre = np.array([fixture_centres[f] for f in self.fixtures]).reshape(-1, 3)
        self.sites = list(fixture_sites)
        self._site_fixture = np.array([self.fixtures.index(fixture_sites[s]) for s in self.sites], dtype=int)
        self.regions = [r for r in regions if r.owner]
        self._reset_done = False

    @classmethod
    def for_scene(cls, noise, objects, fixtures, model: mujoco.MjModel, regions: list[RegionRef]):
        """The perception of one scene: its objects, its ``FixtureSet`` and goal regions."""
        slide = {j: model.jnt_type[model.joint(j).id] == mujoco.mjtJoint.mjJNT_SLIDE for j in fixtures.joints}
        owners = {s: split_region(s, fixtures.placed)[0] for s in fixtures.sites}
        centres = {f: model.body(f).pos.copy() for f in fixtures.placed}  # fixtures are children of the world
        return cls(NoiseModel.coerce(noise), list(objects), slide, owners, centres, regions)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw this episode's biases."""
        nz, n, k = self.noise, len(self.objects), len(self.fixtures)
        sigma = np.asarray(nz.position_bias)
        self.obj_pos = rng.normal(0.0, 1.0, (n, 3)) * sigma
        self.obj_yaw = rng.normal(0.0, nz.yaw_bias, n)
        self.obj_scale = 1.0 + np.clip(rng.normal(0.0, nz.extent_bias, (n, 3)), -nz.extent_clip, nz.extent_clip)
        self.fix_pos = rng.normal(0.0, 1.0, (k, 3)) * sigma
        self.fix_yaw = rng.normal(0.0, nz.yaw_bias, k)
        self._fix_rot = _yaw_rot(self.fix_yaw)
        self.joint_bias = np.where(self._slide, nz.slide_bias, nz.hinge_bias) * rng.normal(0.0, 1.0, len(self.joints))
        self._reset_done = True

    def _fixture_points(self, idx: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Move world points of fixtures ``idx`` by their rigid biases."""
        centre = self._centre[idx]
        return np.einsum("nij,nj->ni", self._fix_rot[idx], points - centre) + centre + self.fix_pos[idx]

    def observe(self, truth: dict, rng: np.random.Generator) -> dict:
        """The noisy version of ``truth`` (the privileged observation); proprioception kept."""
        if not self._reset_done:
            raise RuntimeError("NoisyPerception.observe before reset")
        nz, out = self.noise, dict(truth)
        jitter = nz.position_jitter
        objects, extents = {}, {}
        if self.objects:
            pose = np.array([truth["objects"][o] for o in self.objects])
            pos = pose[:, :3] + self.obj_pos + rng.normal(0.0, jitter, pose[:, :3].shape)
            quat = _quat_mul(_yaw_quat(self.obj_yaw + rng.normal(0.0, nz.yaw_jitter, len(self.objects))), pose[:, 3:])
            for i, name in enumerate(self.objects):
                objects[name] = np.concatenate([pos[i], quat[i]])
                extents[name] = truth["object_extents"][name] * self.obj_scale[i]
            out["objects"], out["object_extents"] = objects, extents
        if self.joints:
            q = np.array([truth["fixtures"][j][0] for j in self.joints])
            q = (
                q
                + self.joint_bias
                + np.where(self._slide, nz.slide_jitter, nz.hinge_jitter) * rng.normal(0.0, 1.0, len(self.joints))
            )
            out["fixtures"] = {j: q[i : i + 1].copy() for i, j in enumerate(self.joints)}
        if self.sites:
            xyz = np.array([truth["fixture_sites"][s] for s in self.sites])
            xyz = self._fixture_points(self._site_fixture, xyz) + rng.normal(0.0, jitter, xyz.shape)
            out["fixture_sites"] = {s: xyz[i].copy() for i, s in enumerate(self.sites)}
        if self.regions:
            regions = dict(truth["regions"])
            for ref in self.regions:
                regions[ref.name] = self._region(ref, truth["regions"][ref.name], objects, rng)
            out["regions"] = regions
        return out

    def _region(self, ref: RegionRef, row: np.ndarray, objects: dict, rng) -> np.ndarray:
        new = row.copy()
        if ref.owner in objects:  # rides on the reported (noisy) pose and size of its object
            i = self.objects.index(ref.owner)
            pose = objects[ref.owner]
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, pose[3:])
            new[:3] = pose[:3] + rot.reshape(3, 3) @ (np.asarray(ref.center) * self.obj_scale[i])
            new[3:6] = row[3:6] * self.obj_scale[i]
            new[6:] = pose[3:]
        else:
            f = self.fixtures.index(ref.owner)
            idx = np.array([f])
            new[:3] = self._fixture_points(idx, row[None, :3])[0] + rng.normal(0.0, self.noise.position_jitter, 3)
            new[6:] = _quat_mul(_yaw_quat(self.fix_yaw[idx]), row[None, 6:])[0]
        return new


# --------------------------------------------------------------------------- cameras
def camera_intrinsics(model: mujoco.MjModel, camera: int, width: int, height: int) -> np.ndarray:
    """``(fx, fy, cx, cy)`` in pixels of a ``width`` x ``height`` image of ``camera``.

    Pixel ``(u, v)`` is column ``u``, row ``v`` (row 0 at the top), its centre at the
    integer index: ``cx = (width - 1) / 2``. MuJoCo's ``fovy`` is vertical; pixels are square.
    """
    f = 0.5 * height / np.tan(0.5 * np.deg2rad(model.cam_fovy[camera]))
    return np.array([f, f, 0.5 * (width - 1), 0.5 * (height - 1)])


_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def camera_pose(data: mujoco.MjData, camera: int) -> tuple[np.ndarray, np.ndarray]:
    """``(position (3,), rotation (3, 3))`` of ``camera`` in the world, OpenCV axes.

    The rotation's columns are the camera's x (image right), y (image down) and z (the
    viewing direction) axes in world coordinates: ``world = pos + rot @ p_camera``.
    """
    return data.cam_xpos[camera].copy(), data.cam_xmat[camera].reshape(3, 3) @ _MJ_TO_CV


def instance_lut(model: mujoco.MjModel, instances: list[str]) -> np.ndarray:
    """``(ngeom + 1,)`` int: geom id -> 1 + index of its instance in ``instances``, else 0.

    A geom belongs to the instance whose body is its root body (a prop's body, a
    fixture's body with its drawers and doors). The last entry (index -1) is 0.
    """
    roots = {model.body(name).id: i + 1 for i, name in enumerate(instances)}
    lut = np.zeros(model.ngeom + 1, dtype=np.int16)
    for g in range(model.ngeom):
        lut[g] = roots.get(int(model.body_rootid[model.geom_bodyid[g]]), 0)
    return lut


def handle_geoms(model: mujoco.MjModel, joint: str) -> list[int]:
    """Geom ids of the handle of fixture part ``joint``: a drawer's or door's fin, a knob's grip."""
    names = (f"{joint}_fin", f"{joint}_grip")
    return [g for g in range(model.ngeom) if model.geom(g).name in names]


def camera_spaces(cameras: tuple[str, ...], width: int, height: int, masks: list[str] | None) -> dict[str, spaces.Dict]:
    """The camera keys of a vision observation (one Dict per key, camera -> array)."""

    def per_camera(space):
        return spaces.Dict({c: space for c in cameras})

    out = {
        "rgb": per_camera(spaces.Box(0, 255, (height, width, 3), np.uint8)),
        "depth": per_camera(spaces.Box(0.0, np.inf, (height, width), np.float32)),
        "camera_intrinsics": per_camera(spaces.Box(-np.inf, np.inf, (4,), np.float64)),
        "camera_pos": per_camera(spaces.Box(-np.inf, np.inf, (3,), np.float64)),
        "camera_rot": per_camera(spaces.Box(-np.inf, np.inf, (3, 3), np.float64)),
    }
    if masks is not None:
        mask = spaces.Box(0, 1, (height, width), np.uint8)
        out["masks"] = per_camera(spaces.Dict({name: mask for name in masks}))
    return out


class CameraRig:
    """Renders the camera keys of a vision observation (one offscreen context, made on
    first use).

    Args:
        model: the compiled model.
        instances: the instances that get masks, in order.
        parts: extra masks after the instances' (a fixture part's handle, say): name -> geom ids.
    """

    def __init__(self, model: mujoco.MjModel, instances: list[str], parts: dict[str, list[int]] | None = None):
        self._model, self.instances = model, list(instances)
        self.parts = {name: np.asarray(ids, dtype=int) for name, ids in (parts or {}).items()}
        self._renderer: CameraRenderer | None = None
        self._lut: np.ndarray | None = None

    def observe(
        self,
        data: mujoco.MjData,
        model_cameras: list[str],
        names: tuple[str, ...],
        width: int,
        height: int,
        masks: bool,
    ) -> dict[str, dict[str, Any]]:
        """``{key: {camera: array}}`` (``masks``: ``{camera: {instance: mask}}``); ``data`` must have
        its kinematics and cameras current."""
        m = self._model
        renderer = self._renderer
        if renderer is None:
            renderer = self._renderer = CameraRenderer(m)
        lut = None
        if masks:
            if self._lut is None:
                self._lut = instance_lut(m, self.instances)
            lut = self._lut
        out: dict[str, dict[str, Any]] = {
            key: {} for key in ("rgb", "depth", "camera_intrinsics", "camera_pos", "camera_rot")
        }
        if masks:
            out["masks"] = {}
        for name, model_name in zip(names, model_cameras, strict=True):
            cid = m.camera(model_name).id
            rgb, depth, geoms = renderer.render(data, cid, width, height, segmentation=masks)
            out["rgb"][name], out["depth"][name] = rgb, depth
            out["camera_intrinsics"][name] = camera_intrinsics(m, cid, width, height)
            out["camera_pos"][name], out["camera_rot"][name] = camera_pose(data, cid)
            if lut is not None:  # (exactly when masks)
                label = lut[geoms]  # geom id -1 (nothing) reads the last entry, 0
                out["masks"][name] = {inst: (label == i + 1).view(np.uint8) for i, inst in enumerate(self.instances)}
                for part, ids in self.parts.items():
                    out["masks"][name][part] = np.isin(np.asarray(geoms), ids).view(np.uint8)
        return out

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class PrivilegedView(gym.ObservationWrapper):
    """An env whose observation is what ``perception="privileged"`` gives, whatever its own mode.

    For the privileged scripted expert, the reference of every perception mode; its
    ``observation_space`` stays the wrapped env's (an agent under test never sees this).
    """

    def observation(self, observation: dict) -> dict:
        return cast("VLCPEnv", self.env.unwrapped).privileged_observation()
