"""Multi-view offscreen rendering of one simulator state (see ``gl_backend`` for set-up).

**One GL context per process.** Every renderer of a process draws in one offscreen
OpenGL context, owned by one daemon thread (:class:`GLThread`) that runs every GL call:
a context is current on one thread at a time, and a thread that owns it needs no
hand-over. Renders are short and serialized. Each renderer keeps what is specific to its
model (a ``MjrContext``: meshes, textures and an offscreen framebuffer; a ``MjvScene``),
made in that context. The framebuffer is as large as the largest image asked so far (up
to the model's ``offwidth`` x ``offheight``), not the model's maximum: a 224x224 view
costs about 1 MB instead of 16 MB. Many envs in one process (a sweep's episodes in
threads) thus share one context, its driver state and its compiled shaders (with
llvmpipe, tens of MB and a JIT compile per context).
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

import mujoco
import numpy as np

from vlcp_gym.errors import VLCPError
from vlcp_gym.gl_backend import INSTALL_HINT

T = TypeVar("T")
FONT_SCALE = mujoco.mjtFontScale.mjFONTSCALE_50.value
"""No image has text: the smallest font textures."""


class RenderingUnavailableError(VLCPError, RuntimeError):
    """No OpenGL backend could create an offscreen context."""


def _unavailable(err: BaseException) -> RenderingUnavailableError:
    return RenderingUnavailableError(
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} could not create an offscreen context ({err}). " + INSTALL_HINT
    )


class GLThread:
    """This process's offscreen GL context and the thread on which it is current.

    :meth:`call` runs a function on that thread and returns its result (or raises its
    error); :meth:`post` queues one without waiting (a destructor's clean-up). Use
    :func:`gl_thread` to get the process's instance.
    """

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[Callable[..., Any], tuple, Future | None]] = queue.SimpleQueue()
        started: Future[None] = Future()
        self._thread = threading.Thread(target=self._loop, args=(started,), name="vlcp-gl", daemon=True)
        self._thread.start()
        started.result()  # the context's error, if it could not be made

    def _loop(self, started: Future) -> None:
        try:
            gl = mujoco.GLContext(64, 64)  # the renderers draw into their own framebuffers
            gl.make_current()
        except Exception as err:  # GL backends raise a zoo of types
            started.set_exception(_unavailable(err))
            return
        self._gl = gl  # kept alive for the process's life
        started.set_result(None)
        while True:
            fn, args, done = self._jobs.get()
            try:
                result = fn(*args)
            except BaseException as err:  # noqa: BLE001 - handed to the caller
                if done is not None:
                    done.set_exception(err)
            else:
                if done is not None:
                    done.set_result(result)

    def call(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` on the GL thread (directly when called from it)."""
        if threading.current_thread() is self._thread:
            return fn(*args)
        done: Future[T] = Future()
        self._jobs.put((fn, args, done))
        return done.result()

    def post(self, fn: Callable[..., Any], *args: Any) -> None:
        """Queue ``fn(*args)`` on the GL thread; errors are dropped."""
        if self._thread.is_alive():
            self._jobs.put((fn, args, None))


_GL: list[GLThread] = []
_GL_LOCK = threading.Lock()


def gl_thread() -> GLThread:
    """The process's :class:`GLThread`, started on first use; :class:`RenderingUnavailableError` without GL."""
    with _GL_LOCK:
        if not _GL:
            _GL.append(GLThread())
        return _GL[0]


def _forget_after_fork() -> None:  # a fork has no GL thread (and must not use its parent's context)
    global _GL_LOCK
    _GL.clear()
    _GL_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_forget_after_fork)


class _ModelContext:
    """One model's GL resources in the process's context: a ``MjrContext`` whose offscreen
    framebuffer grows to the largest image asked, and a ``MjvScene`` that grows when full.

    Every method but ``__init__`` and :meth:`close` runs on the GL thread.
    """

    def __init__(self, model: mujoco.MjModel, max_geom: int | None = None):
        self._model = model
        self._max = (model.vis.global_.offwidth, model.vis.global_.offheight)
        self._gl = gl_thread()
        self._ctx: mujoco.MjrContext | None = None
        self._size = (0, 0)
        self._max_geom = max_geom or max(256, 2 * (model.ngeom + model.nsite + model.nlight) + 64)
        self._scene: mujoco.MjvScene | None = None
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._closed = False

    def _check_size(self, width: int, height: int) -> None:
        if width > self._max[0] or height > self._max[1]:
            raise ValueError(
                f"image {width}x{height} exceeds the offscreen buffer {self._max[0]}x{self._max[1]} "
                "(the model's visual/global offwidth and offheight)"
            )

    def _ready(self, width: int, height: int) -> mujoco.MjrContext:
        """The context, its framebuffer at least ``width`` x ``height`` and bound (GL thread)."""
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} used after close")
        if self._ctx is None:
            vis = self._model.vis.global_
            try:  # the framebuffer at the size asked, not the model's maximum
                vis.offwidth, vis.offheight = width, height
                self._ctx = mujoco.MjrContext(self._model, FONT_SCALE)
            finally:
                vis.offwidth, vis.offheight = self._max
            self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
            self._size = (width, height)
        elif width > self._size[0] or height > self._size[1]:
            self._size = (max(width, self._size[0]), max(height, self._size[1]))
            mujoco.mjr_resizeOffscreen(*self._size, self._ctx)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        return self._ctx

    def _update(self, data: mujoco.MjData, camera: int) -> mujoco.MjvScene:
        """The scene of ``data`` seen from fixed camera ``camera``; a full scene is rebuilt twice as large."""
        self._camera.fixedcamid = camera
        while True:
            if self._scene is None:
                self._scene = mujoco.MjvScene(self._model, maxgeom=self._max_geom)
            mujoco.mjv_updateScene(
                self._model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
            )
            if self._scene.ngeom < self._scene.maxgeom:
                return self._scene
            self._max_geom *= 2
            self._scene = None

    def _draw(self, data: mujoco.MjData, camera: int, width: int, height: int, depth: bool) -> tuple:
        """``(rgb, raw depth or None, scene, ctx, rect)``, both read bottom row first (GL thread)."""
        ctx = self._ready(width, height)
        scene = self._update(data, camera)
        rect = mujoco.MjrRect(0, 0, width, height)
        rgb = np.empty((height, width, 3), np.uint8)
        raw = np.empty((height, width), np.float32) if depth else None
        mujoco.mjr_render(rect, scene, ctx)
        mujoco.mjr_readPixels(rgb, raw, rect, ctx)
        return rgb, raw, scene, ctx, rect

    def close(self) -> None:
        """Free the GL resources (on the GL thread, where they were made)."""
        ctx, self._ctx = getattr(self, "_ctx", None), None
        self._closed = True
        if ctx is not None:
            self._gl.call(ctx.free)

    def __del__(self) -> None:
        ctx = getattr(self, "_ctx", None)
        if ctx is not None:  # never closed: free it on the GL thread, without waiting there from a finalizer
            self._ctx = None
            self._gl.post(ctx.free)


class MultiViewRenderer(_ModelContext):
    """Renders several cameras of one simulator state.

    Args:
        model: the compiled model; its offscreen buffer must fit the largest size asked.
    """

    def render(self, data: mujoco.MjData, cameras: tuple[str, ...], width: int, height: int) -> dict[str, np.ndarray]:
        """``{camera: (height, width, 3) uint8}`` of the state in ``data``."""
        self._check_size(width, height)
        ids = [mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in cameras]
        missing = [c for c, i in zip(cameras, ids, strict=True) if i < 0]
        if missing:
            raise ValueError(f"the model has no camera {missing}")
        return self._gl.call(self._views, data, cameras, ids, width, height)

    def _views(self, data, cameras, ids, width, height) -> dict[str, np.ndarray]:
        views = {}
        for name, camera in zip(cameras, ids, strict=True):
            rgb = self._draw(data, camera, width, height, depth=False)[0]
            views[name] = np.ascontiguousarray(rgb[::-1])
        return views


class CameraRenderer(_ModelContext):
    """RGB, metric depth and geom segmentation of the model's cameras, any size up to the
    offscreen buffer.

    One colour draw yields both the RGB image and the depth buffer (``mujoco.Renderer``
    draws once per kind); the segmentation is a second draw in ID colours. Depth is the
    distance along the camera's viewing axis (m), converted from MuJoCo's reversed-Z
    buffer exactly as ``mujoco.Renderer`` does; images are upright (row 0 at the top).

    Args:
        model: the compiled model.
        max_geom: the scene's first capacity (it doubles when a scene fills it).
    """

    def __init__(self, model: mujoco.MjModel, max_geom: int | None = None):
        super().__init__(model, max_geom)
        # Reversed-Z perspective depth -> metres, in mujoco.Renderer's float32 constants.
        extent = model.stat.extent
        near, far = np.float32(model.vis.map.znear * extent), np.float32(model.vis.map.zfar * extent)
        c = -(far + near) / (far - near)
        d = -(np.float32(2) * far * near) / (far - near)
        self._c, self._d = float(np.float32(-0.5) * c - np.float32(0.5)), float(np.float32(-0.5) * d)

    def render(
        self, data: mujoco.MjData, camera: int, width: int, height: int, segmentation: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(rgb (h, w, 3) uint8, depth (h, w) float32 m, geom ids (h, w) int32 or None)``.

        Geom ids are -1 where no geom is seen (or a non-geom element is drawn).
        """
        if self._closed:
            raise RuntimeError("CameraRenderer.render after close")
        self._check_size(width, height)
        rgb, raw, seg, lut = self._gl.call(self._render, data, camera, width, height, segmentation)
        depth = (self._d / (raw.astype(np.float64) + self._c)).astype(np.float32)[::-1]
        ids = None
        if seg is not None:
            segid = seg[::-1].astype(np.int32) @ np.array([1, 256, 65536], np.int32)  # 0: background
            ids = lut[np.minimum(segid, lut.size - 1)]
        return np.ascontiguousarray(rgb[::-1]), np.ascontiguousarray(depth), ids

    def _render(self, data, camera, width, height, segmentation):
        rgb, raw, scene, ctx, rect = self._draw(data, camera, width, height, depth=True)
        if not segmentation:
            return rgb, raw, None, None
        flags = scene.flags.copy()
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            seg = np.empty((height, width, 3), np.uint8)
            mujoco.mjr_render(rect, scene, ctx)
            mujoco.mjr_readPixels(seg, None, rect, ctx)
        finally:
            np.copyto(scene.flags, flags)
        lut = np.full(scene.ngeom + 2, -1, np.int32)  # the last: ids past the scene's geoms
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[i + 1] = g.objid
        return rgb, raw, seg, lut
