"""Multi-view offscreen rendering of one simulator state (see ``gl_backend`` for set-up)."""

from __future__ import annotations

import os

import mujoco
import numpy as np

from vlcp_gym.errors import VLCPError
from vlcp_gym.gl_backend import INSTALL_HINT


class RenderingUnavailableError(VLCPError, RuntimeError):
    """No OpenGL backend could create an offscreen context."""


class MultiViewRenderer:
    """Renders several cameras of one simulator state, one offscreen context per size.

    Args:
        model: the compiled model; its offscreen buffer must fit the largest size asked.
    """

    def __init__(self, model: mujoco.MjModel):
        self._model = model
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    def _renderer(self, width: int, height: int) -> mujoco.Renderer:
        key = (width, height)
        if key not in self._renderers:
            try:
                self._renderers[key] = mujoco.Renderer(self._model, height=height, width=width)
            except ValueError:
                raise  # an image larger than the offscreen buffer: mujoco's message says so
            except Exception as err:  # GL backends raise a zoo of types
                raise RenderingUnavailableError(
                    f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} could not create an offscreen context ({err}). "
                    + INSTALL_HINT
                ) from err
        return self._renderers[key]

    def render(self, data: mujoco.MjData, cameras: tuple[str, ...], width: int, height: int) -> dict[str, np.ndarray]:
        """``{camera: (height, width, 3) uint8}`` of the state in ``data``."""
        renderer = self._renderer(width, height)
        views = {}
        for camera in cameras:
            renderer.update_scene(data, camera)
            views[camera] = renderer.render()
        return views

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


class CameraRenderer:
    """RGB, metric depth and geom segmentation of the model's cameras, any size up to the
    offscreen buffer, from one offscreen context.

    One colour draw yields both the RGB image and the depth buffer (``mujoco.Renderer``
    draws once per kind); the segmentation is a second draw in ID colours. Depth is the
    distance along the camera's viewing axis (m), converted from MuJoCo's reversed-Z
    buffer exactly as ``mujoco.Renderer`` does; images are upright (row 0 at the top).

    Args:
        model: the compiled model.
    """

    def __init__(self, model: mujoco.MjModel, max_geom: int = 10000):
        self._model = model
        self._max = (model.vis.global_.offwidth, model.vis.global_.offheight)
        try:
            self._gl = mujoco.GLContext(*self._max)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        except Exception as err:  # GL backends raise a zoo of types
            raise RenderingUnavailableError(
                f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} could not create an offscreen context ({err}). "
                + INSTALL_HINT
            ) from err
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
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
        if self._ctx is None:
            raise RuntimeError("CameraRenderer.render after close")
        if width > self._max[0] or height > self._max[1]:
            raise ValueError(f"image {width}x{height} exceeds the offscreen buffer {self._max[0]}x{self._max[1]}")
        self._gl.make_current()
        self._camera.fixedcamid = camera
        scene, rect = self._scene, mujoco.MjrRect(0, 0, width, height)
        mujoco.mjv_updateScene(
            self._model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value, scene
        )
        rgb = np.empty((height, width, 3), np.uint8)
        raw = np.empty((height, width), np.float32)
        mujoco.mjr_render(rect, scene, self._ctx)
        mujoco.mjr_readPixels(rgb, raw, rect, self._ctx)
        depth = (self._d / (raw.astype(np.float64) + self._c)).astype(np.float32)[::-1]
        ids = None
        if segmentation:
            flags = scene.flags.copy()
            scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
            scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
            try:
                seg = np.empty((height, width, 3), np.uint8)
                mujoco.mjr_render(rect, scene, self._ctx)
                mujoco.mjr_readPixels(seg, None, rect, self._ctx)
            finally:
                np.copyto(scene.flags, flags)
            segid = seg[::-1].astype(np.int32) @ np.array([1, 256, 65536], np.int32)  # 0: background
            lut = np.full(scene.ngeom + 2, -1, np.int32)  # the last: ids past the scene's geoms
            for i in range(scene.ngeom):
                g = scene.geoms[i]
                if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                    lut[i + 1] = g.objid
            ids = lut[np.minimum(segid, scene.ngeom + 1)]
        return np.ascontiguousarray(rgb[::-1]), np.ascontiguousarray(depth), ids

    def close(self) -> None:
        """Free the GL resources, with this context current (MjrContext frees whatever
        GL objects are bound in the current context: another renderer's, otherwise)."""
        ctx, self._ctx = getattr(self, "_ctx", None), None
        if ctx is not None:
            with self._gl.as_current():
                ctx.free()
            self._gl.free()

    def __del__(self):
        self.close()
