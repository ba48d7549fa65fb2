"""The Gymnasium environment: one LIBERO-style task on the Franka Panda."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from tasks import TaskSpec
from vlcp_gym.articulation import FixtureSet
from vlcp_gym.layouts import LAYOUTS
from vlcp_gym.objects import get_object
from vlcp_gym.placement import default_models, sample_placements
from vlcp_gym.predicates import GoalChecker, SceneState
from vlcp_gym.registry import reframed_instruction, resolve_task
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
from vlcp_gym.scene import build_scene

CONTROL_DT = 0.05
HORIZON = 500
CAMERAS = {"agentview": "agentview", "sideview": "sideview", "wrist": WRIST_CAMERA}
"""Public camera name -> camera name in the model."""
SETTLE_MAX_S = 2.0
SETTLE_SPEED = 0.005


class SceneNotAvailableError(NotImplementedError):
    """The task's scene layout is not part of the suite (yet)."""


class VLCPEnv(gym.Env):
    """A LIBERO-style manipulation task with a Franka Panda, at 20 Hz.

    **Action** ``Box(8,)`` float64:

    ====  ==================================================================
    0-6   arm joint position targets (rad), clipped to the joint ranges
    7     gripper command in [0, 1]: 0 closed (squeezing, ~20 N a finger), 1 fully open (8 cm)
    ====  ==================================================================

    **Observation** ``Dict``, world frame (origin at the centre of the work surface, z up,
    x away from the robot), metres, radians, quaternions as (w, x, y, z):

    ===================  =======  ==========================================================
    ``arm_qpos``         (7,)     arm joint positions (rad)
    ``arm_qvel``         (7,)     arm joint velocities (rad/s)
    ``arm_ctrl``         (7,)     the arm's current position targets (last action, clipped)
    ``gripper_opening``  (1,)     distance between the fingers (m), 0 to 0.08
    ``ee_pos``           (3,)     tool centre point between the fingertips (m)
    ``ee_quat``          (4,)     hand orientation (w, x, y, z); its z axis points from the
                                  wrist to the fingertips, its y axis along the fingers' travel
    ``ee_jacobian``      (3, 7)   d ee_pos / d arm_qpos (m/rad), translational
    ``ee_jacobian_rot``  (3, 7)   angular velocity of the hand per joint velocity (1/s per rad/s)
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
    ===================  =======  ==========================================================

    **info**: ``success`` (all goal predicates true), ``instruction``, ``task``, and
    ``predicates`` (``{"In(alphabet_soup_1, basket_1_contain_region)": bool}``).

    **Reward** 1.0 on the step the goal holds (the episode then terminates), else 0.0.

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
    ):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r}; expected None or 'rgb_array'")
        self.task = resolve_task(task, family)
        self.instruction = instruction or (reframed_instruction(self.task) if reframe_instruction else self.task.instruction)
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
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

        self.fixtures = FixtureSet(layout, self.model)
        self.scene_state = SceneState(self.model, self.data, layout=self.layout, models=self.fixtures.placed)
        self.goal = GoalChecker.for_task(self.task, self.scene_state)
        self._renderer: MultiViewRenderer | None = None

        self.action_space = spaces.Box(
            low=np.append(self._arm_lo, 0.0), high=np.append(self._arm_hi, 1.0), dtype=np.float64
        )
        inf = np.inf
        box = lambda shape, low=-inf, high=inf: spaces.Box(low, high, shape, np.float64)  # noqa: E731
        self.observation_space = spaces.Dict(
            {
                "arm_qpos": spaces.Box(self._arm_lo, self._arm_hi, dtype=np.float64),
                "arm_qvel": box((7,)),
                "arm_ctrl": spaces.Box(self._arm_lo, self._arm_hi, dtype=np.float64),
                "gripper_opening": box((1,), 0.0, 2 * FINGER_TRAVEL),
                "ee_pos": box((3,)),
                "ee_quat": box((4,)),
                "ee_jacobian": box((3, 7)),
                "ee_jacobian_rot": box((3, 7)),
                "objects": spaces.Dict({name: box((7,)) for name in self.task.objects}),
                "object_extents": spaces.Dict({name: box((3,), 0.0) for name in self.task.objects}),
                **self.fixtures.observation_spaces(),
            }
        )

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qadr] = HOME_QPOS
        d.qpos[self._finger_qadr] = FINGER_TRAVEL
        d.ctrl[self._arm_act] = HOME_QPOS
        d.ctrl[self._finger_act] = FINGER_TRAVEL
        self.fixtures.set_initial_state(self.task, m, d, self.np_random)
        placeables = {**default_models(self.task), **self.fixtures.anchors()}
        for name, (pos, quat) in sample_placements(self.task, self.layout, self.np_random, placeables).items():
            if name not in self._object_qadr:
                continue  # a fixture: it stands where the scene built it
            adr = self._object_qadr[name]
            d.qpos[adr : adr + 3] = pos
            d.qpos[adr + 3 : adr + 7] = quat
        self._settle()
        return self._observation(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (8,) or not np.isfinite(action).all():
            raise ValueError(f"action must be 8 finite numbers (7 joint targets, gripper); got {action!r}")
        d = self.data
        d.ctrl[self._arm_act] = np.minimum(np.maximum(action[:7], self._arm_lo), self._arm_hi)
        d.ctrl[self._finger_act] = (FINGER_TRAVEL + FINGER_SQUEEZE) * min(max(action[7], 0.0), 1.0) - FINGER_SQUEEZE
        mujoco.mj_step(self.model, d, nstep=self.n_substeps)
        info = self._info()
        success = info["success"]
        return self._observation(), float(success), success, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.render_views(("agentview",))["agentview"]

    def render_views(self, cameras=None, width: int | None = None, height: int | None = None) -> dict[str, np.ndarray]:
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

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ internals
    def _settle(self) -> None:
        """Let the props come to rest with the robot holding its home pose."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        steps = int(SETTLE_MAX_S / m.opt.timestep)
        for i in range(steps):
            mujoco.mj_step(m, d, nstep=self.n_substeps // 2)
            if i >= 4 and max(self.scene_state.speed(b) for b in self._object_ids.values()) < SETTLE_SPEED:
                break
        mujoco.mj_forward(m, d)

    def _observation(self) -> dict[str, Any]:
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)  # mj_step leaves positions one substep stale
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._tcp)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self._tcp])
        qpos = d.qpos
        return {
            "arm_qpos": qpos[self._arm_qadr],
            "arm_qvel": d.qvel[self._arm_dadr],
            "arm_ctrl": d.ctrl[self._arm_act],
            "gripper_opening": np.array([min(max(qpos[self._finger_qadr].sum(), 0.0), 2 * FINGER_TRAVEL)]),
            "ee_pos": d.site_xpos[self._tcp].copy(),
            "ee_quat": quat,
            "ee_jacobian": self._jacp[:, self._arm_dadr],
            "ee_jacobian_rot": self._jacr[:, self._arm_dadr],
            "objects": {name: qpos[adr : adr + 7].copy() for name, adr in self._object_qadr.items()},
            "object_extents": {name: extents.copy() for name, extents in self._object_extents.items()},
            **self.fixtures.observation(d),
        }

    def _info(self) -> dict[str, Any]:
        predicates = self.goal.evaluate()
        return {
            "success": all(predicates.values()),
            "predicates": predicates,
            "instruction": self.instruction,
            "task": self.task.name,
        }
