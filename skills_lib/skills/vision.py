"""From camera pixels and depth to world points (numpy only), for ``perception="vision"``.

A vision observation holds, for each camera ``cam``: ``obs["rgb"][cam]`` (h, w, 3),
``obs["depth"][cam]`` (h, w) metres along the viewing axis, ``obs["camera_intrinsics"][cam]``
``(fx, fy, cx, cy)``, ``obs["camera_pos"][cam]`` (3,) and ``obs["camera_rot"][cam]`` (3, 3)
whose columns are the camera's image-right, image-down and viewing axes in the world
(OpenCV style). Pixel ``(u, v)`` is column ``u``, row ``v``, row 0 at the top. Under the
``paper`` protocol this module is the one addition to the seed API.

    K, pos, rot = obs["camera_intrinsics"]["agentview"], obs["camera_pos"]["agentview"], ...
    point = pixel_to_world(u, v, obs["depth"]["agentview"][v, u], K, pos, rot)
"""

import numpy as np


def pixel_to_world(u, v, depth, intrinsics, cam_pos, cam_rot):
    """World point (3,) seen at pixel (u, v) with ``depth`` (m along the viewing axis).

    ``u``, ``v`` and ``depth`` may also be equal-shaped arrays: the result then has a
    trailing axis of 3.
    """
    fx, fy, cx, cy = intrinsics
    depth = np.asarray(depth, dtype=float)
    local = np.stack([(np.asarray(u, float) - cx) / fx * depth, (np.asarray(v, float) - cy) / fy * depth, depth], -1)
    return local @ np.asarray(cam_rot, float).T + np.asarray(cam_pos, float)


def world_to_pixel(point, intrinsics, cam_pos, cam_rot):
    """``(u, v, depth)`` of a world point (3,): the pixel where it appears (floats) and
    its depth; ``depth <= 0`` means the point is behind the camera."""
    fx, fy, cx, cy = intrinsics
    x, y, z = (np.asarray(point, float) - np.asarray(cam_pos, float)) @ np.asarray(cam_rot, float)
    if z <= 0:
        return float("nan"), float("nan"), float(z)
    return float(fx * x / z + cx), float(fy * y / z + cy), float(z)


def depth_to_points(depth, intrinsics, cam_pos, cam_rot):
    """(h, w, 3) world point of every pixel of a depth image."""
    h, w = np.shape(depth)
    v, u = np.mgrid[0:h, 0:w]
    return pixel_to_world(u, v, depth, intrinsics, cam_pos, cam_rot)


def mask_points(mask, depth, intrinsics, cam_pos, cam_rot):
    """(n, 3) world points of the pixels where ``mask`` is set (e.g. ``obs["masks"][cam][name]``).

    Their mean is a rough centre of the visible surface; their highest z is the top.
    """
    v, u = np.nonzero(np.asarray(mask))
    return pixel_to_world(u, v, np.asarray(depth)[v, u], intrinsics, cam_pos, cam_rot).reshape(-1, 3)
