"""What an episode video costs: the same episodes with and without the recorder at 10 fps.

    python -m benchmarks.video_cost [--tasks alphabet_soup ketchup] [--steps 500] [--rounds 3]

Each episode is ``--steps`` control steps of the scripted expert (it holds still once the
task is done, so every episode has the same length, the horizon by default) on the env
without its time limit. With the recorder, ``EpisodeVideo.maybe_capture`` is called at
every step, as the agent calls it, and renders a frame every 2nd step (20 Hz control ->
10 fps); ``close()`` (the end of the encoding) is inside the timing. Rounds interleave the
two modes; the table gives the best round per task and mode, and the breakdown of one
frame (two-view render, caption and composition, pipe write to ffmpeg). The result goes
into docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import vlcp_gym  # noqa: F401  (first: it picks the headless GL backend)
from agents import ScriptedExpert  # noqa: E402
from agents.video import VIDEO_FILE, VIEWS, CaptionInfo, EpisodeVideo, compose_frame  # noqa: E402
from benchmarks.report import machine, write_section  # noqa: E402


def episode(env, steps: int, video_dir: Path | None) -> tuple[float, int, int]:
    """Wall seconds of one episode (reset excluded), frames written, video bytes."""
    base = env.unwrapped
    obs, info = base.reset(seed=0)
    policy = ScriptedExpert(base.task)
    policy.reset(obs, info)
    video = None
    if video_dir is not None:
        video = EpisodeVideo(
            video_dir / VIDEO_FILE,
            fps=10,
            control_hz=base.metadata["render_fps"],
            horizon=steps,
            title=info["instruction"],
        )
    t = time.perf_counter()
    for step in range(steps):
        action = policy.act(obs)
        if video is not None:
            video.maybe_capture(env, step, block=step // 50, gripper=float(action[7]))
        obs, *_ = base.step(action)
    path = None
    if video is not None:
        video.maybe_capture(env, steps, block=(steps - 1) // 50, gripper=float(action[7]), force=True)
        path = video.close()
    elapsed = time.perf_counter() - t
    if video is None:
        return elapsed, 0, 0
    if path is None:
        raise RuntimeError(f"no video was written to {video_dir}: no frame, or the encoder failed (see its warning)")
    return elapsed, video.frames, path.stat().st_size


def frame_breakdown(env, n: int = 100) -> dict[str, float]:
    """Milliseconds per frame: the two-view render, caption + composition."""
    base = env.unwrapped
    base.reset(seed=0)
    base.render_views(VIEWS)
    t = time.perf_counter()
    for _ in range(n):
        views = base.render_views(VIEWS)
    render = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for i in range(n):
        compose_frame(
            views, CaptionInfo(i, 1, 0.0, ("step 3: ValueError: x",) if i % 2 else (), i % 3 == 0, 500, (0, 50))
        )
    compose = (time.perf_counter() - t) / n
    return {"render_ms": 1000 * render, "compose_ms": 1000 * compose}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["alphabet_soup", "ketchup"])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--no-write", action="store_true", help="print only; leave docs/benchmarks.md alone")
    args = parser.parse_args()

    rows = []
    for task in args.tasks:
        env = gym.make("VLCP/ObjectPicks-v0", task=task)
        episode(env, 20, None)  # warm up: GL context, glyph atlas
        with tempfile.TemporaryDirectory() as tmp:
            episode(env, 20, Path(tmp))
            plain, video, frames, size = np.inf, np.inf, 0, 0
            for r in range(args.rounds):
                plain = min(plain, episode(env, args.steps, None)[0])
                seconds, frames, size = episode(env, args.steps, Path(tmp) / f"r{r}")
                video = min(video, seconds)
        breakdown = frame_breakdown(env)
        env.close()
        rows.append((task, plain, video, frames, size, breakdown))
        print(
            f"{task}: {plain:.2f} s without, {video:.2f} s with ({frames} frames, {size / 1e3:.0f} kB); "
            f"render {breakdown['render_ms']:.1f} ms, caption+compose {breakdown['compose_ms']:.2f} ms per frame"
        )

    lines = [
        "## Episode video (`benchmarks/video_cost.py`)",
        "",
        f"Command: `python -m benchmarks.video_cost --tasks {' '.join(args.tasks)} --steps {args.steps} "
        f"--rounds {args.rounds}`; {machine()}; the scripted expert for {args.steps} steps (the horizon) per "
        "episode, without and with `EpisodeVideo.maybe_capture` at every step (a frame every 2nd step: "
        "10 fps, 448x272, H.264 through imageio-ffmpeg's ffmpeg, `close()` included); best of "
        f"{args.rounds} interleaved rounds.",
        "",
        "| task | episode without video | with video | cost per episode | frames | per frame | file |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, plain, video, frames, size, _ in rows:
        extra = video - plain
        lines.append(
            f"| {task} | {plain:.2f} s | {video:.2f} s | **+{extra:.2f} s** ({100 * extra / plain:.0f}%) | "
            f"{frames} | {1000 * extra / max(frames, 1):.1f} ms | {size / 1e3:.0f} kB |"
        )
    render = np.median([b["render_ms"] for *_, b in rows])
    compose = np.median([b["compose_ms"] for *_, b in rows])
    lines += [
        "",
        f"Of a frame: the two-view render {render:.1f} ms, caption and composition {compose:.2f} ms; the "
        "rest is the pipe write and x264's encoding (`-preset veryfast`, about 0.4 s of CPU per 250 frames, in "
        "ffmpeg's own process, so on a free core it overlaps the episode). Against the bare env loop the video "
        "dominates; against a VLCP episode it is one extra render per two steps: a few seconds per 500 steps, "
        "next to K=50's ten model calls (0.05 s each for the offline scripted coder, seconds each for a hosted "
        "model). Video is off by default; `EpisodeVideo(size=...)` renders smaller views.",
    ]
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_section("video_cost", body)


if __name__ == "__main__":
    main()
