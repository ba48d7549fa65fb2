"""Object poses and sizes from the cameras' depth and instance masks (``vision+masks`` perception).

:func:`estimate` turns the 3-D points of one instance's masks (every camera that sees it)
into a box: the top is the 95th percentile of the points' heights, the bottom the lowest
point, the centre the mean of the top surface's points (the points within 1.5 cm of the
top, which both elevated cameras see whole), and the heading the top's principal axis.
:func:`perceive` fills ``obs["objects"]`` and ``obs["object_extents"]`` with these
estimates, keeps the last one of an instance that is hidden, and carries an object that
the closed hand holds along with the hand. Its memory is a dict that the caller keeps
(the control program's module state), so this module has none.
"""
import numpy as np

from .vision import mask_points

TOP_BAND = 0.015
MIN_PIXELS = 3
HOLD_REACH = 0.06


def estimate(obs, name):
    """``(pose (7,), half extents (3,))`` of instance ``name`` from its masks, or None if unseen."""
    clouds = []
    for cam, masks in obs["masks"].items():
        mask = masks.get(name)
        if mask is not None and int(mask.sum()) >= MIN_PIXELS:
            clouds.append(mask_points(mask, obs["depth"][cam], obs["camera_intrinsics"][cam], obs["camera_pos"][cam],
                                      obs["camera_rot"][cam]))
    if not clouds:
        return None
    points = np.concatenate(clouds)
    top, bottom = float(np.percentile(points[:, 2], 95)), max(0.0, float(points[:, 2].min()))
    cap = points[points[:, 2] > top - TOP_BAND][:, :2]
    centre = cap.mean(axis=0)
    spread = cap - centre
    if len(cap) >= 3:
        _, vectors = np.linalg.eigh(spread.T @ spread)
        axis = vectors[:, -1]  # the long side of the top
    else:
        axis = np.array([1.0, 0.0])
    yaw = float(np.arctan2(axis[1], axis[0]))
    local = spread @ np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    half_xy = np.maximum((np.percentile(local, 95, axis=0) - np.percentile(local, 5, axis=0)) / 2, 0.01)
    half_z = max((top - bottom) / 2, 0.005)
    pose = np.array([centre[0], centre[1], bottom + half_z, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    return pose, np.array([half_xy[0], half_xy[1], half_z])


def perceive(obs, memory, names):
    """Put the estimated poses and sizes of ``names`` into ``obs``; ``memory`` (a dict) persists between calls."""
    ee = obs["ee_pos"]
    closed = float(obs["gripper_ctrl"][0]) < 0.5 and float(obs["gripper_opening"][0]) > 0.004
    held = memory.get("held") if closed else None
    obs["objects"], obs["object_extents"] = {}, {}
    for name in names:
        seen = estimate(obs, name)
        if name == held:  # in the hand: it moves with the hand, whatever the cameras see of it
            pose = memory[name][0].copy()
            pose[:3] = ee + memory["offset"]
            memory[name] = (pose, memory[name][1])
        elif seen is not None:
            if name in memory and np.linalg.norm(seen[0][:3] - memory[name][0][:3]) < 0.02:
                seen = (0.5 * (seen[0] + memory[name][0]), 0.5 * (seen[1] + memory[name][1]))  # steady estimates
            memory[name] = seen
        if name in memory:
            obs["objects"][name], obs["object_extents"][name] = memory[name][0].copy(), memory[name][1].copy()
    if closed and held is None:  # the hand just closed: on the nearest object, if it is at the hand
        near = [(float(np.linalg.norm(obs["objects"][n][:3] - ee)), n) for n in obs["objects"]]
        if near and min(near)[0] < HOLD_REACH:
            memory["held"] = min(near)[1]
            memory["offset"] = obs["objects"][memory["held"]][:3] - ee
    elif not closed:
        memory["held"] = None
    return obs


HANDLE_WIDTH = 0.5
"""Slices of an object's top view at least this fraction of its widest slice wide are its round body's."""
HANDLE_REACH = 0.05
"""A handle reaches at least this far (m) past the body's wide slices; the round body's own cap, under
``CAP_REACH``, on its other side."""
CAP_REACH = 0.035


def handled_body(obs, name, step=0.01):
    """``(body centre (2,), handle direction (2,), body radius)`` of a round object with a long handle (a pan),
    from its masks' points seen from above, or None when unseen or it has no handle.

    The points are cut into slices ``step`` (m) thick along their long axis; the widest slices are the round
    body (at least ``HANDLE_WIDTH`` of the widest); points reaching past it on one side are the handle."""
    clouds = [mask_points(masks[name], obs["depth"][cam], obs["camera_intrinsics"][cam], obs["camera_pos"][cam],
                          obs["camera_rot"][cam])[:, :2]
              for cam, masks in obs["masks"].items() if name in masks and int(masks[name].sum()) >= MIN_PIXELS]
    if not clouds or sum(len(c) for c in clouds) < 20:
        return None
    points = np.concatenate(clouds)
    mid = points.mean(axis=0)
    _, vectors = np.linalg.eigh((points - mid).T @ (points - mid))
    axis, across = vectors[:, -1], vectors[:, 0]
    along, side = (points - mid) @ axis, (points - mid) @ across
    bins = np.floor(along / step).astype(int)
    widths = {b: float(np.ptp(side[bins == b])) for b in np.unique(bins) if int((bins == b).sum()) >= 2}
    if not widths:
        return None
    widest = max(widths.values())
    wide = [b for b, w in widths.items() if w >= HANDLE_WIDTH * widest]
    lo, hi = min(wide) * step, (max(wide) + 1) * step
    beyond = (float(along.max()) - hi, lo - float(along.min()))  # how far the points reach past the body
    if max(beyond) < HANDLE_REACH or min(beyond) > CAP_REACH:
        return None  # no handle, or long on both sides (a box): not a handled round body
    body = (bins >= min(wide)) & (bins <= max(wide))
    centre = mid + axis * (lo + hi) / 2 + across * float(np.median(side[body]))
    direction = axis if beyond[0] > beyond[1] else -axis
    return centre, direction, 0.5 * float(np.percentile(side[body], 98) - np.percentile(side[body], 2))
