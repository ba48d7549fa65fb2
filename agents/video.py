"""Episode videos: a caption band over agentview and sideview side by side, as H.264 MP4.

    video = EpisodeVideo(episode_dir / VIDEO_FILE, control_hz=20, fps=10, horizon=500)
    for step ...:
        video.maybe_capture(env, step, block, gripper=action[7], errors=errors)
    video.maybe_capture(env, step, block, gripper, errors, force=True)   # the final state
    path = video.close()

Frames are rendered at the video's rate, not at every control step (at 20 Hz control and
10 fps, every second step), so a frame costs one two-view render and a pipe write. The
video plays in simulated real time (``fps`` is rounded so a whole number of steps lies
between frames). The caption band shows the step and simulated time, the block number
(the ``n`` of ``replan_<n>``), the gripper command, a REPLAN badge for half a second after
each replan, the errors of the current block in red, and a timeline with a tick at every
replan. Text is drawn from a glyph atlas made once with matplotlib's own DejaVu Sans Mono
(no system fonts). Encoding runs in imageio-ffmpeg's bundled ffmpeg (libx264, yuv420p,
``+faststart``), fed through a pipe; the file is written under a temporary name and renamed
into place by :meth:`EpisodeVideo.close`, so a reader never sees half a video.
"""

from __future__ import annotations

import functools
import logging
import os
import re
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np

from vlcp_gym.errors import VLCPError

VIDEO_FILE = "episode.mp4"
"""The file name of an episode's video inside its log folder."""
VIEWS = ("agentview", "sideview")
DEFAULT_FPS = 10
_FrameWriter: TypeAlias = Generator[None, np.ndarray | None, None]
"""imageio-ffmpeg's ``write_frames``: ``send(None)`` starts ffmpeg, then ``send(frame)`` per frame."""
INSTALL_HINT = "install the video extra: pip install 'vlcp-gym[video]' (imageio-ffmpeg ships its own ffmpeg)"

BAND_HEIGHT = 48
_CELL_W, _CELL_H = 7, 14  # glyph cell (px) of the caption font
_FONT_PX = 11.5
_BG = np.array([28, 28, 32], np.float32)
_FG = np.array([235, 235, 235], np.float32)
_DIM = np.array([150, 150, 160], np.float32)
_RED = np.array([255, 95, 85], np.float32)
_BADGE = np.array([245, 190, 40], np.float32)
REPLAN_MARK_S = 0.5

log = logging.getLogger(__name__)


class VideoUnavailableError(VLCPError, RuntimeError):
    """imageio-ffmpeg (the encoder) is not installed."""


@dataclass
class CaptionInfo:
    """What the caption band of one frame says.

    Args:
        step: the control step the frame shows (the state before that step's action).
        block: the block in progress, the ``n`` of its ``replan_<n>`` log folder.
        gripper: the gripper command of that step (0 closed, 1 open); ``None``: not shown.
        errors: the errors of the current block (newest last); the newest is shown in red.
        replan: put the REPLAN badge on this frame.
        horizon: the episode's step limit (for ``step/horizon`` and the timeline).
        replan_steps: steps at which replans happened so far (ticks on the timeline).
    """

    step: int
    block: int | None = None
    gripper: float | None = None
    errors: Sequence[str] = ()
    replan: bool = False
    horizon: int | None = None
    replan_steps: Sequence[int] = field(default_factory=tuple)


def _require_ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError as err:
        raise VideoUnavailableError(f"episode videos need imageio-ffmpeg: {INSTALL_HINT}") from err
    return imageio_ffmpeg


# ---------------------------------------------------------------------- text
@functools.lru_cache(maxsize=1)
def _glyphs() -> np.ndarray:
    """Coverage masks ``(96, cell_h, cell_w)`` in [0, 1] of ASCII 32..126 plus a box for others."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.font_manager import FontProperties

    font_path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSansMono.ttf"
    chars = [chr(c) for c in range(32, 127)]
    dpi = 100
    fig = Figure(figsize=(len(chars) * _CELL_W / dpi, _CELL_H / dpi), dpi=dpi, facecolor="black")
    canvas = FigureCanvasAgg(fig)  # becomes fig.canvas
    prop = FontProperties(fname=str(font_path), size=_FONT_PX * 72 / dpi)
    baseline = 3.5 / _CELL_H  # descender room
    for i, ch in enumerate(chars):
        fig.text(
            (i * _CELL_W + 0.2) / (len(chars) * _CELL_W),
            baseline,
            ch,
            color="white",
            fontproperties=prop,
            va="baseline",
            ha="left",
        )
    canvas.draw()
    atlas = np.asarray(canvas.buffer_rgba())[..., 0].astype(np.float32) / 255.0
    cells = atlas.reshape(_CELL_H, len(chars), _CELL_W).transpose(1, 0, 2)
    unknown = np.zeros((1, _CELL_H, _CELL_W), np.float32)
    unknown[0, 3:-3, 1:-1] = 0.6
    return np.concatenate([cells, unknown]).copy()


def draw_text(image: np.ndarray, text: str, x: int, y: int, color: np.ndarray) -> int:
    """Draw ``text`` into ``image`` (float32 HxWx3) with its top-left at (x, y); return the end x."""
    cells = _glyphs()
    width = image.shape[1]
    n = max(0, min(len(text), (width - x) // _CELL_W))
    if n == 0 or y < 0 or y + _CELL_H > image.shape[0]:
        return x
    codes = np.frombuffer(text[:n].encode("ascii", "replace"), np.uint8).astype(np.int64) - 32
    codes[(codes < 0) | (codes > 94)] = 95
    mask = cells[codes].transpose(1, 0, 2).reshape(_CELL_H, n * _CELL_W)[..., None]
    region = image[y : y + _CELL_H, x : x + n * _CELL_W]
    region += (color - region) * mask
    return x + n * _CELL_W


def _one_line(text: str) -> str:
    """``"step 37: Traceback ...\nZeroDivisionError: x\n-> held"`` -> ``"step 37: ZeroDivisionError: x"``."""
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    if len(lines) <= 1:
        return lines[0] if lines else ""
    cause = next((ln for ln in reversed(lines) if not ln.startswith("->")), lines[-1])
    head = re.match(r"(?:replan at )?step \d+:", lines[0])
    if lines[0] == cause:
        return cause
    return f"{head.group(0)} {cause}" if head else f"{lines[0][:30]} ... {cause}"


def caption_band(width: int, info: CaptionInfo, title: str = "", control_hz: float = 20.0) -> np.ndarray:
    """The ``(BAND_HEIGHT, width, 3)`` uint8 caption band of one frame."""
    band = np.empty((BAND_HEIGHT, width, 3), np.float32)
    band[:] = _BG
    step_text = f"step {info.step}" + (f"/{info.horizon}" if info.horizon else "")
    parts = [step_text, f"t={info.step / control_hz:5.2f}s"]
    if info.block is not None:
        parts.append(f"block {info.block}")
    if info.gripper is not None:
        g = float(info.gripper)
        state = "closed" if g <= 0.05 else "open" if g >= 0.95 else "partly open"
        parts.append(f"gripper {g:.2f} {state}")
    x = draw_text(band, "  ".join(parts), 4, 2, _FG)
    if info.replan:
        label = " REPLAN "
        bx = width - len(label) * _CELL_W - 4
        if bx > x:
            band[2 : 2 + _CELL_H, bx : bx + len(label) * _CELL_W] = _BADGE
            draw_text(band, label, bx, 2, _BG)
    if info.errors:
        count = f"[{len(info.errors)} error{'s' if len(info.errors) > 1 else ''}] " if len(info.errors) > 1 else ""
        draw_text(band, "! " + count + _one_line(info.errors[-1]), 4, 18, _RED)
    elif title:
        draw_text(band, title, 4, 18, _DIM)
    # timeline: progress through the horizon, a tick at each replan
    if info.horizon:
        x0, x1, y0 = 4, width - 4, 38
        band[y0 : y0 + 6, x0:x1] = _BG + 30
        filled = x0 + int(round((x1 - x0) * min(1.0, info.step / info.horizon)))
        band[y0 : y0 + 6, x0:filled] = _DIM
        for s in info.replan_steps:
            tx = x0 + int(round((x1 - x0 - 1) * min(1.0, s / info.horizon)))
            band[y0 - 2 : y0 + 8, tx : tx + 2] = _BADGE
    return band.astype(np.uint8)


def compose_frame(
    views: Mapping[str, np.ndarray],
    caption: CaptionInfo | Mapping[str, Any],
    order: Sequence[str] = VIEWS,
    title: str = "",
    control_hz: float = 20.0,
) -> np.ndarray:
    """The caption band over the views side by side (in ``order``); even height and width."""
    info = caption if isinstance(caption, CaptionInfo) else CaptionInfo(**caption)
    images = [np.asarray(views[name], np.uint8)[..., :3] for name in order if name in views]
    if not images:
        raise ValueError(f"no view among {list(order)} in {sorted(views)}")
    height = max(im.shape[0] for im in images)
    images = [im if im.shape[0] == height else np.pad(im, ((0, height - im.shape[0]), (0, 0), (0, 0))) for im in images]
    top = np.concatenate(images, axis=1)
    # the band on top: a player's controls cover the bottom of a paused video
    frame = np.concatenate([caption_band(top.shape[1], info, title, control_hz), top], axis=0)
    pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2  # yuv420p wants even sizes
    if pad_h or pad_w:
        frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)))
    return np.ascontiguousarray(frame)


# ---------------------------------------------------------------------- recorder
class EpisodeVideo:
    """One H.264 MP4 of one episode, fed frame by frame.

    Args:
        path: the video file (convention: ``<episode log dir>/episode.mp4``, :data:`VIDEO_FILE`).
        fps: the frame rate asked for; the recorder captures every ``round(control_hz / fps)``
            steps, so the video plays in simulated real time (20 Hz control, 10 fps: every 2nd step).
        control_hz: control steps per simulated second (the env's ``metadata["render_fps"]``).
        horizon: the episode's step limit (caption and timeline).
        title: a line shown in the caption band while there are no errors (the instruction, say).
        views: the cameras, left to right.
        size: (width, height) of each view; default: the env's.
        crf: x264 quality (lower is better and larger; 23 is ffmpeg's default).

    Raises:
        VideoUnavailableError: imageio-ffmpeg is not installed (``pip install 'vlcp-gym[video]'``).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        fps: float = DEFAULT_FPS,
        control_hz: float = 20.0,
        horizon: int | None = None,
        title: str = "",
        views: Sequence[str] = VIEWS,
        size: tuple[int, int] | None = None,
        crf: int = 23,
    ):
        if fps <= 0 or control_hz <= 0:
            raise ValueError(f"fps and control_hz must be > 0; got fps={fps}, control_hz={control_hz}")
        self._ffmpeg = _require_ffmpeg()
        self.path = Path(path)
        self.control_hz = float(control_hz)
        self.every = max(1, int(round(self.control_hz / fps)))
        self.fps = self.control_hz / self.every
        self.horizon, self.title = horizon, title
        self.views, self.size, self.crf = tuple(views), size, int(crf)
        self.frames = 0
        self.replan_steps: list[int] = []
        self._tmp = self.path.with_name(f".{self.path.stem}.part{self.path.suffix}")
        self._writer: _FrameWriter | None = None
        self._frame_shape: tuple[int, ...] | None = None
        self._last_block: int | None = None
        self._last_step: int | None = None
        self._mark_until = -1
        self._failed = False
        self._closed = False

    # -- the hook the agent calls every step
    def maybe_capture(
        self,
        env: Any,
        step: int,
        block: int | None = None,
        gripper: float | None = None,
        errors: Sequence[str] = (),
        force: bool = False,
    ) -> bool:
        """Render and add a frame if ``step`` falls on the video's rate (or ``force``); True if it did.

        Call it at every control step with the state about to be acted on, and once more with
        ``force=True`` after the last step. A change of ``block`` marks a replan at ``step``
        (a tick on the timeline, the REPLAN badge on the next half second of frames), whether
        or not a frame is rendered at that step.
        """
        if block is not None and block != self._last_block:
            self._last_block = block
            self.replan_steps.append(step)
            self._mark_until = step + max(1, int(round(REPLAN_MARK_S * self.control_hz)))
        due = force or step % self.every == 0
        if not due or step == self._last_step or self._failed or self._closed:
            return False
        w, h = self.size or (None, None)
        views = env.unwrapped.render_views(self.views, width=w, height=h)
        self._last_step = step
        self.add_frame(
            views,
            CaptionInfo(
                step, block, gripper, tuple(errors), step < self._mark_until, self.horizon, tuple(self.replan_steps)
            ),
        )
        return True

    # -- lower level: any views, any caption
    def add_frame(self, views: Mapping[str, np.ndarray], caption: CaptionInfo | Mapping[str, Any]) -> None:
        """Compose ``caption`` over ``views`` (left to right in ``self.views``) and encode the frame."""
        if self._closed:
            raise RuntimeError(f"{self.path}: the video is closed")
        if self._failed:
            return
        frame = compose_frame(views, caption, self.views, self.title, self.control_hz)
        if self._frame_shape is None:
            self._frame_shape = frame.shape
        elif frame.shape != self._frame_shape:
            raise ValueError(
                f"frame size {frame.shape[1]}x{frame.shape[0]} differs from the video's "
                f"{self._frame_shape[1]}x{self._frame_shape[0]}"
            )
        try:
            if self._writer is None:
                self._writer = self._start(frame.shape[1], frame.shape[0])
            self._writer.send(frame)
            self.frames += 1
        except Exception as err:  # noqa: BLE001 - a broken encoder must not end the episode; say so
            self._failed = True
            log.warning("episode video %s: the encoder failed, no more frames will be written: %s", self.path, err)
            self._abort()

    def _start(self, width: int, height: int) -> _FrameWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        writer = self._ffmpeg.write_frames(
            str(self._tmp),
            (width, height),
            fps=self.fps,
            codec="libx264",
            pix_fmt_out="yuv420p",
            quality=None,
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-preset", "veryfast", "-crf", str(self.crf), "-movflags", "+faststart"],
        )
        writer.send(None)  # start ffmpeg
        return writer

    def _abort(self) -> None:
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:  # noqa: BLE001
                pass
            self._writer = None
        self._tmp.unlink(missing_ok=True)

    def close(self) -> Path | None:
        """Finish the file and rename it into place; its path, or None if no frame was written."""
        if self._closed:
            return self.path if self.path.exists() and not self._failed else None
        self._closed = True
        if self._writer is None or self._failed:
            self._abort()
            return None
        try:
            self._writer.close()
        except Exception as err:  # noqa: BLE001
            log.warning("episode video %s: the encoder failed at the end: %s", self.path, err)
            self._writer = None
            self._failed = True
            self._tmp.unlink(missing_ok=True)
            return None
        self._writer = None
        os.replace(self._tmp, self.path)
        return self.path

    def __enter__(self) -> EpisodeVideo:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
