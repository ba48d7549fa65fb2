"""The Gymnasium environment: one LIBERO-style task on the Franka Panda."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from tasks import TaskSpec
from vlcp_gym.articulation import FixtureSet
from vlcp_gym.errors import VLCPError
from vlcp_gym.layouts import LAYOUTS
from vlcp_gym.objects import get_object
from vlcp_gym.perception import (
    NOISE_SEED_STREAM,
    VISION_MODES,
    CameraRig,
    GoalRegions,
    NoiseModel,
    NoisyPerception,
    camera_spaces,
    check_camera_options,
    check_perception,
    fixture_geometry,
    fixture_geometry_spaces,
    fresh,
    handle_geoms,
)
from vlcp_gym.placement import Placeable, default_models, sample_placements
from vlcp_gym.predicates import GoalChecker, SceneState
from vlcp_gym.rendering import MultiViewRenderer
from vlcp_gym.robot import (
    ARM_ACTUATORS,
    ARM_JOINTS,
    FINGER_ACTUATORS,
    FINGER_JOINTS,
    FINGER_SQUEEZE,
    FINGER_TRAVEL,
    HOME_QPOS,
    TCP_SITE,
    WRIST_CAMERA,
)
from vlcp_gym.scene import ROBOT_BASE, build_scene
from vlcp_gym.task_lookup import reframed_instruction, resolve_task

CONTROL_DT = 0.05
CAMERAS = {"agentview": "agentview", "sideview": "sideview", "wrist": WRIST_CAMERA}
"""Public camera name -> camera name in the model."""
OBS_CAMERAS = ("agentview", "sideview")
"""Cameras of a vision observation by default (the wrist camera may be added)."""
OBS_IMAGE_SIZE = (64, 64)
"""Default (width, height) of the camera arrays in a vision observation."""
PROPRIO_KEYS = (
    "arm_qpos",
    "arm_qvel",
    "arm_ctrl",
    "gripper_ctrl",
    "gripper_opening",
    "ee_pos",
    "ee_quat",
    "ee_jacobian",
    "ee_jacobian_rot",
)
SETTLE_MAX_S = 2.0
"""Simulated time (s) that settling at reset may take at most (every task's scene rests within 0.2 s)."""
SETTLE_SPEED = 0.005


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when it is a contiguous ascending run, else the array."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index


class SceneNotAvailableError(VLCPError, NotImplementedError):
    """The task's scene layout is not part of the suite (yet)."""


class VLCPEnv(gym.Env[dict[str, Any], np.ndarray]):
    """A LIBERO-style manipulation task with a Franka Panda, at 20 Hz.

    **Action** ``Box(8,)`` float64:

    ====  ==================================================================
    0-6   arm joint position targets (rad), clipped to the joint ranges
    7     gripper command in [0, 1]: 0 closed (squeezing, ~20 N a finger), 1 fully open (8 cm)
    ====  ==================================================================

    **Observation** ``Dict``, world frame (origin at the centre of the work surface, z up,
    x away from the robot), metres, radians, quaternions as (w, x, y, z). Every mode has the
    proprioception (truthful in every mode):

    ===================  =======  ==========================================================
    ``arm_qpos``         (7,)     arm joint positions (rad)
    ``arm_qvel``         (7,)     arm joint velocities (rad/s)
    ``arm_ctrl``         (7,)     the arm's current position targets (last action, clipped)
    ``gripper_ctrl``     (1,)     the last gripper command, clipped to [0, 1] (1 after reset)
    ``gripper_opening``  (1,)     distance between the fingers (m), 0 to 0.08
    ``ee_pos``           (3,)     tool centre point between the fingertips (m)
    ``ee_quat``          (4,)     hand orientation (w, x, y, z); its z axis points from the
                                  wrist to the fingertips, its y axis along the fingers' travel
    ``ee_jacobian``      (3, 7)   d ee_pos / d arm_qpos (m/rad), translational
    ``ee_jacobian_rot``  (3, 7)   angular velocity of the hand per joint velocity (1/s per rad/s)
    ===================  =======  ==========================================================

    ``perception="privileged"`` (default) and ``"noisy"`` add the world state below. Under
    ``noisy`` it is reported as a perception stack would: Gaussian noise seeded by the
    reset seed, with these default standard deviations (constants of
    :mod:`vlcp_gym.perception`; override with ``perception_noise=NoiseModel(...)``):

    ==========================  ==================================  ========================
    per object and episode      position x, y 1.2 cm (mean 1.5 cm   ``NOISE_POSITION_BIAS``
                                horizontal), z 0.4 cm; yaw 5 deg;   ``NOISE_YAW_BIAS``
                                extents x (1 +- 10%), at most 25%   ``NOISE_EXTENT_BIAS``
    per step on top             position 2 mm an axis; yaw 1 deg    ``NOISE_POSITION_JITTER``,
                                                                    ``NOISE_YAW_JITTER``
    per fixture and episode     a rigid shift (as an object's) and  (the same)
                                a 5 deg turn of all its sites and
                                regions; 2 mm a point per step
    drawer / hinge joints       1 cm / 5 deg per episode, 2 mm /    ``NOISE_SLIDE_*``,
                                1 deg per step                      ``NOISE_HINGE_*``
    ==========================  ==================================  ========================

    A region owned by an object follows the object's reported pose and size; a region of
    the scene's surface stays exact. The world-state keys:

    ===================  =======  ==========================================================
    ``objects``          Dict     instance name -> (7,): position (m) and quaternion of the
                                  object's bounding-box centre
    ``object_extents``   Dict     instance name -> (3,): half size of the bounding box in the
                                  object's frame (m); constant
    ``fixtures``         Dict     joint of a moving part (``wooden_cabinet_1_top_drawer``) ->
                                  (1,): 0 closed, growing as it opens (m or rad; see
                                  ``vlcp_gym.articulation``); only in scenes with articulated fixtures
    ``fixture_sites``    Dict     site -> (3,) position: ``<fixture>_<part>_handle`` (grasp
                                  point), ``<fixture>_door_hinge``, ``<fixture>_<region>``
                                  (centre of the region's floor), ``<shelf>_<region>_opening``
                                  (front edge of a shelf layer's floor: its way in)
    ``regions``          Dict     every region a goal predicate names -> (10,): centre (3,
                                  world), half size (3, along the region frame's axes) and the
                                  frame's quaternion (4: the owner's body frame; identity for a
                                  scene region, a flat rectangle at z = 0 with half height 0).
                                  ``In`` holds when the object's centre is inside this box
    ===================  =======  ==========================================================

    Constant geometry, the same under ``noisy`` (lengths and joint limits, no poses; the
    robot's base is the frame everything else is measured in):

    ===================  =======  ==========================================================
    ``robot_base``       (3,)     position of the robot's base (m, world)
    ``fixture_extents``  Dict     fixture instance -> (3,): half size of its bounding box in
                                  its own frame (m); it stands on the floor (its top at
                                  twice the z half size)
    ``fixture_parts``    Dict     joint of a moving part -> Dict: ``kind`` (str: ``drawer``,
                                  ``door`` or ``knob``), ``range`` (2,) of the joint,
                                  ``open_at`` and ``closed_at`` (1,): where ``Open``/``TurnOn``
                                  and ``Close``/``TurnOff`` start to hold, ``handle_reach``
                                  (1,): how far the ``_handle`` site stands out in front of
                                  the part's front (m; 0 on a knob); only with moving parts
    ``fixture_regions``  Dict     region that rides on a moving part
                                  (``wooden_cabinet_1_top_region``) -> that part's joint (str)
    ===================  =======  ==========================================================

    ``perception="vision"`` and ``"vision+masks"`` reveal no object, fixture or owner-region
    number: instead of the keys above, ``regions`` holds only scene regions (task
    geometry fixed in the world; absent when the goal names none) and, for each camera of
    ``obs_cameras`` (a Dict camera -> array under each key), at ``obs_image_size``:

    =====================  =============  ==================================================
    ``rgb``                (h, w, 3) u8   the camera image, row 0 at the top
    ``depth``              (h, w) f32     distance along the viewing axis (m)
    ``camera_intrinsics``  (4,)           fx, fy, cx, cy (pixels; pixel (u, v) is column u,
                                          row v, its centre at the integer index)
    ``camera_pos``         (3,)           camera position (world)
    ``camera_rot``         (3, 3)         camera axes in the world, OpenCV style (columns: image
                                          right, image down, viewing direction)
    ``masks``              Dict           ``vision+masks`` only: camera -> instance (objects and
                                          fixtures) -> (h, w) u8, 1 where the instance is seen
    =====================  =============  ==================================================

    ``skills.vision.pixel_to_world(u, v, depth[v, u], K, pos, rot)`` turns a pixel into a world
    point. :meth:`camera_observation` renders the same keys at any size (e.g. full size at a
    replan). The truth of every mode is :meth:`privileged_state`, for traces and the
    privileged expert, never part of ``obs`` or ``info``.

    **info**: ``success`` (all goal predicates true), ``instruction``, ``task``, and
    ``predicates`` (``{"In(alphabet_soup_1, basket_1_contain_region)": bool}``).

    **Reward** 1.0 on the step the goal holds (the episode then terminates), else 0.0.

    **Starting State** ``reset(seed=s)`` draws everything below from ``s`` (the same seed
    gives the same start; ``seed=None`` continues the generator of the last seeded reset):

    - The arm stands at ``vlcp_gym.robot.HOME_QPOS`` (hand pointing down, its tool centre
      0.30 m above the point (-0.08, 0)), holding it as its targets; the gripper is fully
      open (8 cm, ``gripper_ctrl`` 1).
    - Fixtures stand where the scene layout puts them. Each articulated part is closed
      (``q = 0``), unless the task's ``init`` says ``Open`` / ``Turnon``: then it starts at a
      position drawn uniformly from the part's ``init_open`` range.
    - Each object of the task stands in the region its ``init`` names (``On`` / ``In``): its
      footprint centre uniform in a scene rectangle, with a yaw from the rectangle's
      ``yaw_range``, or inside another instance's region with any yaw; footprints on one
      support keep ``vlcp_gym.placement.CLEARANCE`` (1.5 cm) apart. Objects are set down
      1 mm over their support, then the physics runs (the arm holding its pose) until every
      object moves slower than ``SETTLE_SPEED`` (5 mm/s), for at most ``SETTLE_MAX_S`` (2 s).
    - Under ``noisy``, the per-episode errors are drawn afresh from a stream of its own
      (seeded by ``[s, NOISE_SEED_STREAM]``), so the world is the same with or without noise.

    **Episode End**

    1. Termination: every goal predicate of the task holds (``info["success"]``, reward 1.0).
    2. Truncation: the registered ids (``VLCP/<family>-v0`` and ``VLCP/<LIBERO name>-v0``)
       wrap the env in a ``TimeLimit`` of ``vlcp_gym.registration.HORIZON`` (500) steps,
       25 s; ``VLCPEnv`` itself never truncates (``truncated`` is always ``False``).

    **Arguments** are keywords of ``gymnasium.make``; on a family id, ``task`` picks the task
    (default: the family's first), a task's own id has it::

        >>> import gymnasium as gym, vlcp_gym
        >>> env = gym.make("VLCP/ObjectPicks-v0", task="ketchup", perception="noisy")
        >>> obs, info = env.reset(seed=0)

    ``reset`` takes ``seed``; it accepts ``options`` and ignores it.

    Args:
        task: a task id (LIBERO name or alias) or a :class:`tasks.TaskSpec`.
        family: restricts ``task`` to one family (the family ids pass it).
        render_mode: ``"rgb_array"`` makes ``render()`` return the agentview image.
        width, height: default image size of ``render`` and ``render_views``.
        visuals: ``"fast"`` (default; low-poly robot, no shadows) or ``"high"``
            (shipped meshes, shadows, 4x MSAA).
        instruction: replaces the task's language instruction.
        reframe_instruction: on an Object Picks task, use the paper's reframed phrasing
            ("put the ketchup in the basket") instead of LIBERO's.
        perception: ``"privileged"``, ``"noisy"``, ``"vision"`` or ``"vision+masks"``.
        perception_noise: a :class:`~vlcp_gym.perception.NoiseModel` (or a dict of its
            fields) replacing the default noise of ``noisy``.
        obs_cameras: cameras of a vision observation (default agentview and sideview; add
            ``"wrist"`` for the hand camera).
        obs_image_size: (width, height) of a vision observation's camera arrays, rendered
            every step (two 64 px views cost about 4 ms a step on a CPU: docs/benchmarks.md).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(1 / CONTROL_DT)}

    def __init__(
        self,
        task: str | TaskSpec | None = None,
        family: str | None = None,
        render_mode: str | None = None,
        width: int = 224,
        height: int = 224,
        visuals: str = "fast",
        instruction: str | None = None,
        reframe_instruction: bool = False,
        perception: str = "privileged",
        perception_noise: NoiseModel | dict[str, Any] | None = None,
        obs_cameras: tuple[str, ...] = OBS_CAMERAS,
        obs_image_size: tuple[int, int] = OBS_IMAGE_SIZE,
    ) -> None:
        self.perception = check_perception(perception, perception_noise)
        self.perception_noise = NoiseModel.coerce(perception_noise) if self.perception == "noisy" else None
        self.obs_cameras, self.obs_image_size = check_camera_options(obs_cameras, obs_image_size, CAMERAS)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r}; expected None or 'rgb_array'")
        self.task = resolve_task(task, family)
        self.instruction = instruction or (
            reframed_instruction(self.task) if reframe_instruction else self.task.instruction
        )
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        layout = LAYOUTS.get(self.task.scene)
        if layout is None:
            raise SceneNotAvailableError(f"scene {self.task.scene} of task {self.task.name!r} is not built yet")
        self.layout = layout

        spec = build_scene(layout, self.task.objects, visuals)
        spec.visual.global_.offwidth = max(1024, self.width)
        spec.visual.global_.offheight = max(1024, self.height)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.n_substeps = int(round(CONTROL_DT / self.model.opt.timestep))

        m = self.model
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS])
        self._arm_dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in ARM_JOINTS])
        self._finger_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in FINGER_JOINTS])
        self._arm_act = np.array([m.actuator(a).id for a in ARM_ACTUATORS])
        self._finger_act = np.array([m.actuator(a).id for a in FINGER_ACTUATORS])
        self._tcp = m.site(TCP_SITE).id
        self._arm_lo, self._arm_hi = m.jnt_range[[m.joint(j).id for j in ARM_JOINTS]].T.copy()
        self._object_ids = {name: m.body(name).id for name in self.task.objects}
        self._object_qadr = {name: m.jnt_qposadr[m.body_jntadr[i]] for name, i in self._object_ids.items()}
        self._object_extents = {
            name: np.array(get_object(category).half_extents) for name, category in self.task.objects.items()
        }
        self._extents_stack = np.array(list(self._object_extents.values())).reshape(-1, 3)
        self._finger_q0, self._finger_q1 = (int(a) for a in self._finger_qadr)
        # Slices where the arm's entries are contiguous (they are: the robot comes first).
        self._arm_q, self._arm_v, self._arm_u = (_as_slice(a) for a in (self._arm_qadr, self._arm_dadr, self._arm_act))
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

        self.fixtures = FixtureSet(layout, self.model)
        self._geometry = fixture_geometry(self.fixtures.placed, ROBOT_BASE)  # constant keys
        self.scene_state = SceneState(self.model, self.data, layout=self.layout, models=self.fixtures.placed)
        self.goal = GoalChecker.for_task(self.task, self.scene_state)
        self._renderer: MultiViewRenderer | None = None
        self.regions = GoalRegions(self.task, layout, {**default_models(self.task), **self.fixtures.placed}, m)
        self._grip = 1.0  # the last gripper command
        self.instances = [*self.task.objects, *self.fixtures.placed]
        """Instance names of ``masks`` (objects, then fixtures)."""
        handles = {f"{j}_handle": handle_geoms(m, j) for j in self.fixtures.joints}
        self.handle_masks = {name: ids for name, ids in handles.items() if ids}
        """``masks`` after the instances': each fixture part's handle (``<instance>_<part>_handle``) -> its geoms."""
        self._rig = CameraRig(m, self.instances, self.handle_masks)
        self._noise: NoisyPerception | None = None
        self._noise_rng: np.random.Generator | None = None  # seeded at reset
        if self.perception == "noisy":
            self._noise = NoisyPerception.for_scene(
                perception_noise, self.task.objects, self.fixtures, m, self.regions.refs
            )
        self._observe = {"privileged": self._privileged_observation, "noisy": self._noisy_observation}.get(
            self.perception, self._vision_observation
        )

        self.action_space = spaces.Box(
            low=np.append(self._arm_lo, 0.0), high=np.append(self._arm_hi, 1.0), dtype=np.float64
        )
        self.observation_space = self._observation_space()

    def _observation_space(self) -> spaces.Dict:
        inf = np.inf
        box = lambda shape, low=-inf, high=inf: spaces.Box(low, high, shape, np.float64)  # noqa: E731
        out: dict[str, spaces.Space[Any]] = {
            "arm_qpos": spaces.Box(self._arm_lo, self._arm_hi, dtype=np.float64),
            "arm_qvel": box((7,)),
            "arm_ctrl": spaces.Box(self._arm_lo, self._arm_hi, dtype=np.float64),
            "gripper_ctrl": box((1,), 0.0, 1.0),
            "gripper_opening": box((1,), 0.0, 2 * FINGER_TRAVEL),
            "ee_pos": box((3,)),
            "ee_quat": box((4,)),
            "ee_jacobian": box((3, 7)),
            "ee_jacobian_rot": box((3, 7)),
        }
        if self.perception in VISION_MODES:
            scene = [r.name for r in self.regions.refs if not r.owner]
            if scene:
                out["regions"] = spaces.Dict({n: box((10,)) for n in scene})
            masks = [*self.instances, *self.handle_masks] if self.perception == "vision+masks" else None
            out.update(camera_spaces(self.obs_cameras, *self.obs_image_size, masks))
        else:
            out["objects"] = spaces.Dict({name: box((7,)) for name in self.task.objects})
            out["object_extents"] = spaces.Dict({name: box((3,), 0.0) for name in self.task.objects})
            out.update(self.fixtures.observation_spaces())
            out.update(fixture_geometry_spaces(self._geometry))
            out.update(self.regions.space())
        return spaces.Dict(out)

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qadr] = HOME_QPOS
        d.qpos[self._finger_qadr] = FINGER_TRAVEL
        d.ctrl[self._arm_act] = HOME_QPOS
        d.ctrl[self._finger_act] = FINGER_TRAVEL
        self.fixtures.set_initial_state(self.task, m, d, self.np_random)
        placeables: dict[str, Placeable] = {**default_models(self.task), **self.fixtures.anchors()}
        for name, (pos, quat) in sample_placements(self.task, self.layout, self.np_random, placeables).items():
            if name not in self._object_qadr:
                continue  # a fixture: it stands where the scene built it
            adr = self._object_qadr[name]
            d.qpos[adr : adr + 3] = pos
            d.qpos[adr + 3 : adr + 7] = quat
        self._settle()
        self._grip = 1.0
        self.regions.settle(d)
        if self._noise is not None:
            if seed is not None or self._noise_rng is None:
                self._noise_rng = np.random.default_rng(None if seed is None else [seed, NOISE_SEED_STREAM])
            self._noise.reset(self._noise_rng)
        return self._observe(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (8,) or not np.isfinite(action).all():
            raise ValueError(f"action must be 8 finite numbers (7 joint targets, gripper); got {action!r}")
        d = self.data
        d.ctrl[self._arm_u] = np.minimum(np.maximum(action[:7], self._arm_lo), self._arm_hi)
        self._grip = grip = min(max(float(action[7]), 0.0), 1.0)
        d.ctrl[self._finger_act] = (FINGER_TRAVEL + FINGER_SQUEEZE) * grip - FINGER_SQUEEZE
        mujoco.mj_step(self.model, d, nstep=self.n_substeps)
        info = self._info()
        success = info["success"]
        return self._observe(), float(success), success, False, info

    def render(self) -> np.ndarray | None:
        """The agentview image (``(height, width, 3)`` uint8) with ``render_mode="rgb_array"``, else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_views(("agentview",))["agentview"]

    def render_views(
        self, cameras: Iterable[str] | None = None, width: int | None = None, height: int | None = None
    ) -> dict[str, np.ndarray]:
        """``{camera: (height, width, 3) uint8}`` of the current state.

        Args:
            cameras: names among ``agentview``, ``sideview``, ``wrist`` (default: all).
        """
        cameras = tuple(CAMERAS) if cameras is None else tuple(cameras)
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise ValueError(f"unknown camera(s) {unknown}; cameras: {', '.join(CAMERAS)}")
        if self._renderer is None:
            self._renderer = MultiViewRenderer(self.model)
        views = self._renderer.render(
            self.data, tuple(CAMERAS[c] for c in cameras), width or self.width, height or self.height
        )
        return {c: views[CAMERAS[c]] for c in cameras}

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._rig.close()

    # ------------------------------------------------------------------ internals
    def _settle(self) -> None:
        """Let the props come to rest with the robot holding its home pose."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        chunk = max(1, self.n_substeps // 2)  # physics steps between two speed checks
        for i in range(max(1, round(SETTLE_MAX_S / (chunk * m.opt.timestep)))):  # SETTLE_MAX_S of simulated time
            mujoco.mj_step(m, d, nstep=chunk)
            if i >= 4 and max(self.scene_state.speed(b) for b in self._object_ids.values()) < SETTLE_SPEED:
                break
        mujoco.mj_forward(m, d)

    def _observation(self) -> dict[str, Any]:
        """The observation of the current state under the env's perception mode."""
        return self._observe()

    def _privileged_observation(self) -> dict[str, Any]:
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)  # mj_step leaves positions one substep stale
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._tcp)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self._tcp])
        qpos = d.qpos
        q = qpos.copy()  # one copy; the objects' poses are views of it
        dof = self._arm_v
        obs = {
            "arm_qpos": q[self._arm_q],
            "arm_qvel": d.qvel[dof].copy(),
            "arm_ctrl": d.ctrl[self._arm_u].copy(),
            "gripper_ctrl": np.array([self._grip]),
            "gripper_opening": np.array(
                [min(max(qpos[self._finger_q0] + qpos[self._finger_q1], 0.0), 2 * FINGER_TRAVEL)]
            ),
            "ee_pos": d.site_xpos[self._tcp].copy(),
            "ee_quat": quat,
            "ee_jacobian": self._jacp[:, dof].copy(),
            "ee_jacobian_rot": self._jacr[:, dof].copy(),
            "objects": {name: q[adr : adr + 7] for name, adr in self._object_qadr.items()},
            "object_extents": dict(zip(self._object_extents, self._extents_stack.copy(), strict=True)),
            **self.fixtures.observation(d),
            **fresh(self._geometry),
        }
        if self.regions.names:
            obs["regions"] = self.regions.rows(d)
        return obs

    def _noisy_observation(self) -> dict[str, Any]:
        assert self._noise is not None  # this method is `_observe` only when perception="noisy"
        if self._noise_rng is None:  # the rng is seeded at reset, as NoisyPerception.observe requires
            raise RuntimeError("NoisyPerception.observe before reset")
        return self._noise.observe(self._privileged_observation(), self._noise_rng)

    def _vision_observation(self) -> dict[str, Any]:
        full = self._privileged_observation()
        obs = {key: full[key] for key in PROPRIO_KEYS}
        scene = {r.name: full["regions"][r.name] for r in self.regions.refs if not r.owner}
        if scene:
            obs["regions"] = scene
        obs.update(self.camera_observation(self.obs_cameras, *self.obs_image_size))
        return obs

    def privileged_state(self) -> dict[str, Any]:
        """The true world state, whatever the perception mode: ``objects``,
        ``object_extents``, ``fixtures``, ``fixture_sites`` and ``regions`` as the
        ``privileged`` observation has them (fresh arrays).

        For traces, analysis and the privileged expert; never put it in what an agent sees.
        """
        full = self._privileged_observation()
        return {key: value for key, value in full.items() if key not in PROPRIO_KEYS}

    def privileged_observation(self) -> dict[str, Any]:
        """The observation that ``perception="privileged"`` would give now (for experts)."""
        return self._privileged_observation()

    def camera_observation(
        self,
        cameras: Iterable[str] | None = None,
        width: int | None = None,
        height: int | None = None,
        masks: bool | None = None,
    ) -> dict[str, dict[str, Any]]:
        """The camera keys of a vision observation (``rgb``, ``depth``, ``camera_intrinsics``,
        ``camera_pos``, ``camera_rot`` and, with ``masks``, ``masks``), rendered now at any size.

        Args:
            cameras: names among ``agentview``, ``sideview``, ``wrist`` (default: ``obs_cameras``).
            width, height: image size (default: the env's ``width`` and ``height``).
            masks: include instance masks (default: when the mode is ``vision+masks``).
        """
        cameras = self.obs_cameras if cameras is None else tuple(cameras)
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise ValueError(f"unknown camera(s) {unknown}; cameras: {', '.join(CAMERAS)}")
        masks = self.perception == "vision+masks" if masks is None else masks
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # camera poses as the renderer will see them
        return self._rig.observe(
            self.data,
            [CAMERAS[c] for c in cameras],
            cameras,
            int(width or self.width),
            int(height or self.height),
            masks,
        )

    def _info(self) -> dict[str, Any]:
        predicates = self.goal.evaluate()
        return {
            "success": all(predicates.values()),
            "predicates": predicates,
            "instruction": self.instruction,
            "task": self.task.name,
        }


def unwrap(env: gym.Env) -> VLCPEnv:
    """The :class:`VLCPEnv` under ``env``'s wrappers (``env.unwrapped``, typed as what it is).

    Raises ``TypeError`` when ``env`` is not a VLCP-Gym env.
    """
    base = env.unwrapped
    if not isinstance(base, VLCPEnv):
        raise TypeError(f"expected a VLCP-Gym env (gym.make('VLCP/<Family>-v0', task=...)); got {type(base).__name__}")
    return base
