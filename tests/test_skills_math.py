"""The seed skills' quaternion math against dm_control's ``transformations`` (an independent reference)."""

import numpy as np
import pytest

# dm_control is in the test extra only where its labmaze dependency has a wheel (not 3.13).
tr = pytest.importorskip(
    "dm_control.utils.transformations",
    reason="dm_control (the independent quaternion reference) is not installed: on Python 3.13 "
    "the test extra leaves it out, because its dependency labmaze has no 3.13 wheel",
)

from skills_lib.skills.motion import move_to_target, orientation_error, quat_multiply, topdown_quat
from skills_lib.skills.pick_place import yaw_of

rng = np.random.default_rng(0)


def _random_quat():
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


@pytest.mark.parametrize("trial", range(20))
def test_quat_multiply_and_orientation_error_match_dm_control(trial):
    a, b = _random_quat(), _random_quat()
    np.testing.assert_allclose(quat_multiply(a, b), tr.quat_mul(a, b), atol=1e-12)
    # orientation_error(a, b) is the world-frame rotation vector w with exp(w) * a = b.
    w = orientation_error(a, b)
    turned = tr.quat_mul(tr.axisangle_to_quat(w), a)
    assert min(np.abs(turned - b).max(), np.abs(turned + b).max()) < 1e-9


@pytest.mark.parametrize("yaw", [-2.5, -np.pi / 2, 0.0, 0.4, 1.9])
def test_topdown_quat_points_down_with_the_fingers_along_yaw(yaw):
    mat = tr.quat_to_mat(topdown_quat(yaw))[:3, :3]
    np.testing.assert_allclose(mat[:, 2], [0, 0, -1], atol=1e-12)  # hand z: down
    np.testing.assert_allclose(mat[:, 1], [np.cos(yaw), np.sin(yaw), 0], atol=1e-12)  # finger travel
    assert np.isclose(np.cos(yaw_of(topdown_quat(yaw)) - (yaw + np.pi / 2)), 1.0)  # hand x: 90 deg past the fingers


@pytest.mark.parametrize(("yaw", "tilt"), [(0.3, 0.5), (-2.4, -0.5), (1.2, 0.2)])
def test_topdown_quat_tilt_leans_the_fingertips_about_the_finger_line(yaw, tilt):
    mat = tr.quat_to_mat(topdown_quat(yaw, tilt))[:3, :3]
    np.testing.assert_allclose(mat[:, 1], [np.cos(yaw), np.sin(yaw), 0], atol=1e-12)  # finger travel kept level
    lean = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    np.testing.assert_allclose(mat[:, 2], np.cos(tilt) * np.array([0, 0, -1]) + np.sin(tilt) * lean, atol=1e-12)


def test_move_to_target_steps_along_the_error_within_its_caps():
    J = rng.normal(size=(3, 7))
    q = rng.normal(size=7)
    target = np.array([0.3, 0.0, 0.0])
    action = move_to_target(q, J, np.zeros(3), target, gripper=0.0, max_step=0.01, lam=1e-3, dq_cap=1.0)
    dx = J @ (action[:7] - q)
    np.testing.assert_allclose(dx, [0.01, 0, 0], atol=1e-4)  # the capped Cartesian step, realised
    assert action[7] == 0.0
    capped = move_to_target(q, J, np.zeros(3), target, max_step=0.01, dq_cap=1e-3)
    assert np.abs(capped[:7] - q).max() <= 1e-3 + 1e-12
