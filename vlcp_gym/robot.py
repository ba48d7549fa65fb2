"""The Franka Panda of gymnasium-robotics, loaded from the installed package.

The arm, its meshes and actuators come from
``gymnasium_robotics/envs/assets/kitchen_franka/franka_assets`` (Apache-2.0) and are
never copied into this repository. :func:`load_panda` returns an ``MjSpec`` ready to be
attached to a scene, with the changes grasping needs:

* gravity compensation on every link, so that a position target is held without sag;
* finger servos stiffened (kp 500 -> 1000) so thin walls (bowl rims) are gripped firmly,
  and allowed to aim ``FINGER_SQUEEZE`` past closed, so a closed gripper squeezes;
* finger contacts with ``condim=3``; with the scene's elliptic cones and ``impratio=10``
  held objects do not creep out of the fingers;
* a ``tcp`` site at the centre between the fingertips (the tool centre point of
  ``obs["ee_pos"]`` and ``obs["ee_jacobian"]``) and a ``wrist`` camera on the hand;
* in the ``fast`` visual preset, the 2.4k-face collision meshes double as visuals (the
  shipped 134k-face visual meshes dominate CPU rendering time).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import mujoco
import numpy as np

from vlcp_gym.errors import VLCPError

PREFIX = "panda/"
"""Every name of the robot in a composed scene starts with this."""
ARM_JOINTS = tuple(f"{PREFIX}joint{i}" for i in range(1, 8))
FINGER_JOINTS = (f"{PREFIX}finger_left", f"{PREFIX}finger_right")
ARM_ACTUATORS = ARM_JOINTS  # each joint's servo carries the joint's name
FINGER_ACTUATORS = FINGER_JOINTS
HAND_BODY = f"{PREFIX}link7"
FINGER_BODIES = (f"{PREFIX}finger_left", f"{PREFIX}finger_right")
TCP_SITE = f"{PREFIX}tcp"
WRIST_CAMERA = f"{PREFIX}wrist"

# Shipped name -> our name (before the prefix).
_RENAMES = {
    **{f"robot:panda0_joint{i}": f"joint{i}" for i in range(1, 8)},
    **{f"panda0_joint{i}": f"joint{i}" for i in range(1, 8)},
    **{f"panda0_link{i}": f"link{i}" for i in range(8)},
    "robot:panda0_finger_joint1": "finger_left",
    "robot:panda0_finger_joint2": "finger_right",
    "r_gripper_finger_joint": "finger_left",
    "l_gripper_finger_joint": "finger_right",
    "panda0_leftfinger": "finger_left",
    "panda0_rightfinger": "finger_right",
}

#: Gripper pointing down, fingers travelling along y, tool centre 0.30 m above (-0.08, 0) (rad).
HOME_QPOS = np.array([0.0, -0.326, 0.0, -2.409, 0.0, 0.513, 0.0])
#: Opening of one finger when fully open (m); the gripper opening is twice this.
FINGER_TRAVEL = 0.04
#: Distance of the tool centre point from the link-7 flange along its z axis (m).
TCP_OFFSET = 0.2425
FINGER_KP = 1000.0
#: How far past closed the finger servos aim when the gripper is commanded shut (m): a
#: grip of ~FINGER_KP x this per finger (~20 N), so a rim held by the fingertips tilts less.
FINGER_SQUEEZE = 0.02
HAND_QUAT = [0.92388, 0.0, 0.0, -0.382683]


class RobotAssetsNotFoundError(VLCPError, RuntimeError):
    """gymnasium-robotics (which ships the Panda meshes) is not installed."""


def xyaxes_to_quat(x_axis, y_axis) -> np.ndarray:
    """Quaternion (w, x, y, z) of a frame given its x and y axes (MJCF's ``xyaxes``)."""
    x = np.asarray(x_axis, float)
    x /= np.linalg.norm(x)
    y = np.asarray(y_axis, float)
    y = y - x * (x @ y)
    y /= np.linalg.norm(y)
    mat = np.column_stack([x, y, np.cross(x, y)])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.ravel())
    return quat


def franka_assets_dir() -> Path:
    """Folder of the Panda model inside the installed gymnasium-robotics package."""
    spec = importlib.util.find_spec("gymnasium_robotics")  # locate without importing
    if spec is None or not spec.submodule_search_locations:
        raise RobotAssetsNotFoundError(
            "gymnasium-robotics is not installed; it ships the Franka Panda model. "
            "Install it with `pip install gymnasium-robotics`."
        )
    folder = Path(spec.submodule_search_locations[0]) / "envs/assets/kitchen_franka/franka_assets"
    if not (folder / "chain.xml").is_file():
        raise RobotAssetsNotFoundError(f"no Franka Panda model at {folder}; reinstall gymnasium-robotics")
    return folder


def load_panda(visuals: str = "fast") -> mujoco.MjSpec:
    """Return the Panda as an ``MjSpec`` (root body ``link0``); attach it with ``PREFIX``.

    Args:
        visuals: ``"fast"`` renders the collision meshes (2.4k faces); ``"high"`` keeps
            the shipped visual meshes (134k faces: alone, about 3.5x slower to render on a
            CPU; the scene's ``high`` preset adds shadows and MSAA, about 20x in all).
    """
    if visuals not in ("fast", "high"):
        raise ValueError(f"visuals={visuals!r}; expected 'fast' or 'high'")
    folder = franka_assets_dir()
    xml = f"""<mujoco model="panda">
      <include file="{folder / "assets.xml"}"/>
      <worldbody><include file="{folder / "chain.xml"}"/></worldbody>
      <include file="{folder / "actuator.xml"}"/>
    </mujoco>"""
    spec = mujoco.MjSpec.from_string(xml)
    # The shipped meshdir is relative to its includer: make every mesh path absolute.
    spec.meshdir = ""
    for mesh in spec.meshes:
        mesh.file = str(folder / "meshes" / Path(mesh.file).relative_to(folder))
    spec.compiler.degree = False

    meshes = {m.name: m for m in spec.meshes}
    for geom in spec.geoms:
        if geom.type != mujoco.mjtGeom.mjGEOM_MESH or geom.contype != 0:
            continue
        if visuals == "fast":
            geom.meshname = geom.meshname.replace("_viz", "_col")
        geom.group = 2  # robot visuals in group 2; groups 0-2 are rendered
    if visuals == "fast":
        for name, mesh in meshes.items():
            if name.endswith("_viz"):
                spec.delete(mesh)

    for element in [*spec.bodies, *spec.joints, *spec.actuators]:
        element.name = _RENAMES.get(element.name, element.name)
    for act in spec.actuators:
        act.target = _RENAMES.get(act.target, act.target)
    for body in spec.bodies[1:]:  # every link, not the world
        body.gravcomp = 1.0
    finger_bodies = [name.removeprefix(PREFIX) for name in FINGER_BODIES]
    for geom in spec.geoms:
        if geom.parent.name in finger_bodies and geom.contype:
            geom.condim = 3
    for name in FINGER_ACTUATORS:
        act = spec.actuator(name.removeprefix(PREFIX))
        act.gainprm[0] = FINGER_KP
        act.biasprm[1] = -FINGER_KP
        act.ctrlrange = [-FINGER_SQUEEZE, FINGER_TRAVEL]

    hand = spec.body(HAND_BODY.removeprefix(PREFIX))
    spec.site("end_effector").group = 5  # hide the shipped grey marker
    # The hand (and so the fingers' travel, its y axis) is turned -45 deg about the flange.
    hand.add_site(
        name=TCP_SITE.removeprefix(PREFIX), pos=[0, 0, TCP_OFFSET], quat=HAND_QUAT, size=[0.005, 0, 0], group=5
    )
    # Beside the hand (off the fingers' opening axis), looking past the fingertips.
    side = np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4), 0.0])  # the hand's x axis in link 7
    cam_pos = 0.07 * side + [0, 0, 0.09]
    forward = np.array([0, 0, TCP_OFFSET + 0.06]) - cam_pos
    right = np.cross(forward, -side)
    hand.add_camera(
        name=WRIST_CAMERA.removeprefix(PREFIX),
        pos=cam_pos.tolist(),
        quat=xyaxes_to_quat(right, np.cross(right, forward)),
        fovy=80,
    )
    return spec
