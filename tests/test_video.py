"""Pictures: episode videos (agents.video), Gymnasium's RecordVideo on every family, the video in the
report, and the against-K plots of a K sweep."""

from __future__ import annotations

import json
import re
import subprocess

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import pytest
from gymnasium.wrappers import RecordVideo
from support import CHROMIUM_FLAGS, chromium

from agents.video import VIDEO_FILE, CaptionInfo, EpisodeVideo, compose_frame
from tasks import FAMILIES, all_tasks


def _record(env, path, steps=24, error_at=None):
    """A hold-still episode of ``steps`` steps with a replan every 20 steps; the recorder's frame steps."""
    obs, info = env.reset(seed=0)
    video = EpisodeVideo(path, fps=10, control_hz=env.metadata["render_fps"], horizon=500, title=info["instruction"])
    hold = np.append(obs["arm_qpos"], 1.0)
    captured = []
    for step in range(steps):
        errors = (
            [
                f"step {error_at}: Traceback (most recent call last):\nZeroDivisionError: division by zero\n"
                "-> the arm held its position"
            ]
            if error_at is not None and step >= error_at
            else []
        )
        if video.maybe_capture(env, step, block=step // 20, gripper=hold[7], errors=errors):
            captured.append(step)
        env.step(hold)
    if video.maybe_capture(env, steps, block=(steps - 1) // 20, gripper=hold[7], force=True):
        captured.append(steps)
    return video.close(), captured, video


def test_episode_video_is_h264_at_the_video_rate_with_a_caption(soup_env, tmp_path):
    path, captured, video = _record(soup_env, tmp_path / "ep" / VIDEO_FILE, steps=24, error_at=15)
    assert path == tmp_path / "ep" / VIDEO_FILE and path.is_file()
    assert not list(path.parent.glob(".*part*")), "the temporary file is renamed into place"
    assert captured == list(range(0, 24, 2)) + [24]  # every 2nd step at 20 Hz -> 10 fps, plus the final state
    assert video.replan_steps == [0, 20]
    reader = imageio.get_reader(path, format="ffmpeg")
    meta = reader.get_meta_data()
    frames = [f for f in reader]
    reader.close()
    assert meta["codec"] == "h264" and meta["fps"] == 10.0 and "yuv420p" in meta["pix_fmt"]
    assert meta["size"] == (448, 48 + 224)  # the caption band over agentview | sideview
    assert len(frames) == len(captured)
    band = [f[:48].astype(int) for f in frames]
    badge = np.array([245, 190, 40])

    def has(colour, image, tol=60):
        return bool((np.abs(image - colour).sum(-1) < tol).sum() > 20)

    assert has(badge, band[0][:18]), "REPLAN badge on the first frame"
    assert has(badge, band[4][:18]) and not has(badge, band[5][:18]), "the badge lasts half a second (10 steps)"
    assert has(badge, band[10][:18]), "badge again at the replan at step 20"

    def reddish(image):  # thin text loses saturation to chroma subsampling: count red-dominant pixels
        return int(((image[..., 0] - image[..., 1] > 50) & (image[..., 0] > 110)).sum())

    assert reddish(band[7][16:34]) == 0 and reddish(band[8][16:34]) > 50, "the error line appears from step 16"
    assert band[0][2:16].std() > 20, "the first caption line holds text"


def test_caption_accepts_a_dict_and_frames_are_even_sized():
    views = {"agentview": np.zeros((101, 99, 3), np.uint8), "sideview": np.zeros((101, 99, 3), np.uint8)}
    frame = compose_frame(views, {"step": 3, "block": 0, "gripper": 0.5, "horizon": 500})
    assert frame.shape == (150, 198, 3)  # 101 + 48 rows, padded to even for yuv420p
    assert compose_frame(views, CaptionInfo(step=0)).shape == frame.shape


def test_no_frame_no_file(tmp_path):
    video = EpisodeVideo(tmp_path / VIDEO_FILE)
    assert video.close() is None and not (tmp_path / VIDEO_FILE).exists()


@pytest.mark.parametrize("family", FAMILIES)
def test_gymnasium_record_video_writes_an_mp4_on_every_family(tmp_path, family):
    from vlcp_gym.env import LAYOUTS

    task = next((t for t in all_tasks() if t.family == family and t.scene in LAYOUTS), None)
    if task is None:
        pytest.skip(f"no scene of the {family} family is built yet")
    env = RecordVideo(
        gym.make(f"VLCP/{family}-v0", task=task.name, render_mode="rgb_array"),
        str(tmp_path / "videos"),
        episode_trigger=lambda i: True,
        video_length=8,
    )
    obs, _ = env.reset(seed=0)
    hold = np.append(obs["arm_qpos"], 1.0)
    for _ in range(10):
        env.step(hold)
    env.close()
    (mp4,) = (tmp_path / "videos").glob("*.mp4")
    reader = imageio.get_reader(mp4, format="ffmpeg")
    meta = reader.get_meta_data()
    reader.close()
    assert meta["fps"] == 20.0 and meta["size"] == (224, 224)


def test_the_episode_page_plays_the_video_in_headless_chromium(soup_env, tmp_path):
    browser = chromium()
    from vlcp_bench.analysis import summarize
    from vlcp_bench.jobs import slugify
    from vlcp_bench.report import write_report

    out = tmp_path / "run"
    log_dir = out / "episodes" / "ep0" / "alphabet_soup_seed0"
    _record(soup_env, log_dir / VIDEO_FILE, steps=30)
    row = {
        "key": "vlcp/scripted|K=10|alphabet_soup|seed=0",
        "task": soup_env.unwrapped.task.name,
        "family": "ObjectPicks",
        "model": "vlcp/scripted",
        "K": 10,
        "seed": 0,
        "success": False,
        "steps": 30,
        "replans": 3,
        "log_dir": str(log_dir.relative_to(out)),
        "instruction": "pick up the soup",
    }
    write_report(out, summarize([row]), [row], [])
    page = out / "pages" / f"{slugify(row['key'])}.html"
    text = page.read_text()
    assert text.index("<video") < text.index("result row")
    # the same page with a probe that writes the player's state into the DOM
    probe = page.with_name("probe.html")
    script = (
        "<pre id='probe'>pending</pre><script>setInterval(function(){var v=document.querySelector('video');"
        "document.getElementById('probe').textContent=JSON.stringify({readyState:v.readyState,"
        "duration:v.duration,width:v.videoWidth,error:v.error&&v.error.code});},50);</script>"
    )
    probe.write_text(text.replace("</body>", script + "</body>"))
    dom = subprocess.run(
        [
            browser,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=10000",
            "--dump-dom",
            probe.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    found = re.search(r"<pre id=\"probe\">(.*?)</pre>", dom.stdout)
    assert found, dom.stdout[-2000:] + dom.stderr[-2000:]
    state = json.loads(found.group(1).replace("&quot;", '"'))
    assert state["error"] is None and state["readyState"] >= 2 and state["duration"] > 0, state
    assert state["width"] == 448


def _sweep_rows(Ks):
    rows = []
    for k in Ks:
        for family, n in (("ObjectPicks", 4), ("Kitchen", 3)):
            for seed in range(n):
                replans = -(-120 // k)
                rows.append(
                    {
                        "key": f"m|K={k}|{family}|{seed}",
                        "model": "vlcp/scripted",
                        "options": "",
                        "K": k,
                        "family": family,
                        "task": f"t_{family}",
                        "seed": seed,
                        "success": seed < n - (k > 100),
                        "steps": 120,
                        "replans": replans,
                        "scripted": True,
                        "calls": [{"prompt_tokens": 100, "cached_tokens": 50, "output_tokens": 20, "code_valid": True}]
                        * replans,
                    }
                )
    return rows


def test_a_sweep_of_three_or_more_K_values_plots_success_and_replans_against_K(tmp_path):
    from vlcp_bench import plots
    from vlcp_bench.analysis import summarize

    rows = _sweep_rows([10, 50, 500])
    figures = plots.write_all(summarize(rows), rows, tmp_path / "three")
    names = {p.name for p in figures}
    assert {"success_vs_K.png", "replans_vs_K.png"} <= names
    for name in ("success_vs_K.png", "replans_vs_K.png"):
        image = imageio.imread(tmp_path / "three" / name)
        assert image.shape[1] >= 600 and image[..., :3].std() > 10
    rows = _sweep_rows([50, 500])
    assert not {"success_vs_K.png", "replans_vs_K.png"} & {
        p.name for p in plots.write_all(summarize(rows), rows, tmp_path / "two")
    }
