"""Fixture handles from the cameras' depth and masks (``vision+masks`` perception).

:func:`perceive_parts` fills ``obs["fixture_sites"]`` (``<part>_handle``, ``<part>_handle_end``
and, for a door, ``<part>_hinge``) and ``obs["fixtures"]`` (the part's joint position) with
estimates, so that the phase machine ``HandleMove`` runs as it does on reported sites:

* the handle is the mean of its mask's points (``<part>_handle``, every camera);
* the fixture's front is a side of its top (a long side when it has several handles: a
  cabinet is wider than deep): the one that faces from the fixture's centre toward its handles'
  mean. A drawer's or door's handle points out of that front,
  a knob's grip along its own long axis (the front's axis when the grip is too small to tell);
* a drawer's position is how far its handle stands out past the fixture's other drawer
  handles (they are taken as closed), or, with no other handle in view, past the front (a
  fixture with drawers is a cabinet: its front is a long side); a door's hinge is at the front's far edge from the
  handle, and its angle is the handle's angle about the hinge from the closed door's line;
* a part whose position the masks cannot tell is taken at ``assumed`` (open when the goal
  is to close it, closed when the goal is to open it).

A handle that the closed hand holds from the program's start (``held``) is at the hand (the
fingers hide part of it). A handle the cameras do not see now keeps its last estimate (``memory``, a dict kept by the
caller); one never seen is at the closed hand when the hand holds something there.
"""
import numpy as np

from .scripted_perception import HOLD_REACH, MIN_PIXELS, estimate
from .vision import mask_points

SPREAD = 0.9
"""The estimate's half extents (from the 5th to the 95th percentile of the top's points) over the true ones."""
SQUARE = 1.15
"""A top whose sides differ by less than this ratio is square: any side may be the front."""
CLOSED_STANDOUT = 0.022
"""How far (m) a closed drawer's handle mask centre lies inside the front that :func:`front` estimates (the top's
points stop short of its edge): a drawer is open by its handle's standout past the front plus this."""
AXIS_RATIO = 3.0
"""A knob grip's points spread this many times more along one axis than across before that axis is trusted."""


def part_points(obs, name):
    """(n, 3) world points of mask ``name`` over every camera (n may be 0)."""
    clouds = [np.zeros((0, 3))]
    for cam, masks in obs["masks"].items():
        mask = masks.get(name)
        if mask is not None and int(mask.sum()) > 0:
            clouds.append(mask_points(mask, obs["depth"][cam], obs["camera_intrinsics"][cam], obs["camera_pos"][cam],
                                      obs["camera_rot"][cam]))
    return np.concatenate(clouds)


def front(obs, fixture, toward, handles=1):
    """``(centre (3,), half extents along (out, side) (2,), top z, out (3,), side (3,))`` of a fixture's front,
    or None when it is unseen. With two or more ``handles`` (a cabinet's drawers) the front is a long side of
    the fixture's top (wider than deep), else any side: ``out`` is the horizontal axis among those that points
    most toward ``toward`` (its handles' mean, (3,)); ``side`` is ``out`` turned 90 degrees counter-clockwise."""
    seen = estimate(obs, fixture)
    if seen is None:
        return None
    pose, half = seen
    half = half / SPREAD
    yaw = 2 * np.arctan2(pose[6], pose[3])
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(toward[:2]) - pose[:2]
    candidates = [(np.array([-s, c]), half[1], half[0])]  # across the long side (axis 0 of the estimate)
    if half[0] < SQUARE * half[1] or handles < 2:
        candidates.append((np.array([c, s]), half[0], half[1]))
    candidates += [(-a, h_out, h_side) for a, h_out, h_side in candidates]
    out, half_out, half_side = max(candidates, key=lambda item: float(item[0] @ d))
    return (pose[:3], np.array([half_out, half_side]), float(pose[2] + half[2]), np.array([out[0], out[1], 0.0]),
            np.array([-out[1], out[0], 0.0]))


def _rotate(v, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0])


def perceive_parts(obs, memory, parts, held=()):
    """Put the estimated sites and joint positions of ``parts`` into ``obs``.

    ``parts``: ``(part, fixture, kind, assumed)`` tuples, e.g. ``("wooden_cabinet_1_top_drawer",
    "wooden_cabinet_1", "drawer", 0.0)``; ``memory`` (a dict) persists between calls. ``held``: parts whose
    handle the closed hand may hold from the start (a move an earlier program began, not a missed grasp):
    while the hand stays closed such a handle is at the hand. Returns ``obs``.
    """
    sites, joints = dict(obs.get("fixture_sites", {})), dict(obs.get("fixtures", {}))
    closed = float(obs["gripper_ctrl"][0]) < 0.5 and float(obs["gripper_opening"][0]) > 0.004
    handles = {}
    for part, *_ in parts:
        points = part_points(obs, f"{part}_handle")
        if len(points) >= MIN_PIXELS:
            handles[part] = points
    for part, fixture, kind, assumed in parts:
        points = handles.get(part)
        if points is None:
            if part not in memory and closed:  # never seen: behind the hand that holds it
                memory[part] = {f"{part}_handle": obs["ee_pos"].copy(),
                                f"{part}_handle_end": obs["ee_pos"] + [0.0, -0.02, 0.0], "q": float(assumed)}
            if part in memory:
                entry = memory[part]
                sites.update({k: v.copy() for k, v in entry.items() if k != "q"})
                joints[part] = np.array([entry["q"]])
            continue
        handle = points.mean(axis=0)
        if part in held and part not in memory and closed and np.linalg.norm(handle - obs["ee_pos"]) < HOLD_REACH:
            memory["held " + part] = True  # a move that an earlier program began: the hand holds the handle
        if memory.get("held " + part) and closed:
            handle = obs["ee_pos"].copy()  # the fingers hide part of it: it is at the hand
        mates = [handles[p].mean(axis=0) for p, f, *_ in parts if f == fixture and p in handles]
        # a fixture with drawers is a cabinet, wider than deep: its front is a long side even when one handle shows
        seen = front(obs, fixture, np.mean(mates, axis=0) if mates else handle, max(len(mates), 2 * (kind == "drawer")))
        if seen is None:
            continue
        centre, half, top, out, side = seen
        axis, q, entry = out, float(assumed), {"top": np.array([centre[0], centre[1], top])}
        if kind == "drawer":
            others = [float(handles[p].mean(axis=0) @ out) for p, f, k, _ in parts if f == fixture and k == kind
                      and p != part and p in handles]
            others += [float(p2.mean(axis=0) @ out) for n2, p2 in memory.get("drawers_" + fixture, {}).items()
                       if n2 != part and n2 not in handles]
            if others:
                q = max(0.0, float(handle @ out) - float(np.median(others)))
            else:  # no other drawer to compare with: how far the handle stands out of the front
                q = max(0.0, float(handle @ out) - float(centre @ out) - half[0] + CLOSED_STANDOUT)
        elif kind == "knob":
            flat = points[:, :2] - points[:, :2].mean(axis=0)
            values, vectors = np.linalg.eigh(flat.T @ flat)
            if len(points) >= 4 and values[1] > AXIS_RATIO * max(values[0], 1e-12):
                axis = np.array([*vectors[:, 1], 0.0])
                axis *= 1.0 if axis @ out >= 0 else -1.0
        elif kind == "door":
            toward = -1.0 if float((handle - centre) @ side) > 0 else 1.0  # the hinge: the front's far edge
            hinge = centre + out * half[0] + side * toward * half[1]
            hinge[2] = handle[2]
            radius = (handle - hinge) * [1.0, 1.0, 0.0]
            shut = -toward * side  # from the hinge along the closed door
            q = float(np.arctan2(shut[0] * radius[1] - shut[1] * radius[0], shut @ radius))
            turn = 1.0 if q >= 0 else -1.0  # the way it opens (counter-clockwise: +)
            q = abs(q)
            axis = _rotate(out, turn * q)  # the handle turns with the door
            entry[f"{part}_hinge"] = hinge
        entry.update({f"{part}_handle": handle, f"{part}_handle_end": handle + 0.02 * axis, "q": q})
        memory[part] = entry
        if kind == "drawer":
            memory.setdefault("drawers_" + fixture, {})[part] = points
        sites.update({k: v.copy() for k, v in entry.items() if k not in ("q", "top")})
        joints[part] = np.array([q])
    obs["fixture_sites"], obs["fixtures"] = sites, joints
    return obs


def fixture_top(memory, part):
    """The top centre (3,) of the fixture of ``part`` as last estimated, or None."""
    entry = memory.get(part)
    return None if entry is None or "top" not in entry else entry["top"].copy()
