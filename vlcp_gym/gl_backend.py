"""Choice of MuJoCo's headless OpenGL backend.

MuJoCo reads ``MUJOCO_GL`` when it is imported, so :func:`select_gl_backend` runs in
``vlcp_gym/__init__.py`` before anything imports mujoco: when the variable is unset it
picks EGL if ``libEGL`` loads, else OSMesa if ``libOSMesa`` loads. A user's own setting
is never overridden. This module must not import mujoco.
"""

from __future__ import annotations

import ctypes
import os
import sys
import warnings

_LIBRARIES = {"egl": ("libEGL.so.1", "libEGL.so"), "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")}
INSTALL_HINT = (
    "Headless rendering needs EGL or OSMesa. On Debian/Ubuntu: "
    "`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libopengl0` (EGL) "
    "or `apt-get install libosmesa6` (OSMesa); or set MUJOCO_GL to a backend that works here."
)


def _loads(names: tuple[str, ...]) -> bool:
    for name in names:
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def select_gl_backend() -> str | None:
    """Set ``MUJOCO_GL`` to a headless backend when it is unset; return the backend."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if "mujoco" in sys.modules:
        warnings.warn(
            "mujoco was imported before vlcp_gym with MUJOCO_GL unset, so it chose its windowed "
            "default and headless rendering will fail without a display. Import vlcp_gym first, "
            "or set MUJOCO_GL=egl (or osmesa) in the environment.",
            stacklevel=3,
        )
        return None
    for backend, libraries in _LIBRARIES.items():
        if _loads(libraries):
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    return None
