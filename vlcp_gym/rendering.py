"""Multi-view offscreen rendering of one simulator state (see ``gl_backend`` for set-up)."""

from __future__ import annotations

import os

import mujoco
import numpy as np

from vlcp_gym.gl_backend import INSTALL_HINT


class RenderingUnavailableError(RuntimeError):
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
