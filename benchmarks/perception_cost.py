"""Cost of each ``perception=`` mode per env step, and of the camera keys by image size.

    python -m benchmarks.perception_cost [--steps 300]

Per mode: ``env.step`` time on alphabet_soup (Panda + 7 props) and the bytes of one
observation (what the sandbox copies each step). Then ``camera_observation`` (the vision
keys of agentview + sideview) at several sizes, with and without masks, and bare
``mujoco.Renderer`` RGB + depth draws of the same two views for reference. Best of 5
rounds. Written to the "Perception" section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import vlcp_gym  # noqa: F401  (first: it picks the headless GL backend, before mujoco loads)

# isort: split
import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.report import machine, write_section
from vlcp_gym import unwrap

MODES = ("privileged", "noisy", "vision", "vision+masks")
SIZES = ((64, 64), (128, 128), (224, 224))
TWO_VIEWS = ("agentview", "sideview")


def _best(fn, n: int, rounds: int = 5) -> float:
    """Best seconds per call of ``fn`` over ``rounds`` rounds of ``n`` calls."""
    best = np.inf
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def _nbytes(obs) -> int:
    return sum(_nbytes(v) for v in obs.values()) if isinstance(obs, dict) else int(np.asarray(obs).nbytes)


def _bare_draws(renderer: mujoco.Renderer, data: mujoco.MjData) -> None:
    """RGB, then depth, of the two views with a bare ``mujoco.Renderer``."""
    for cam in TWO_VIEWS:
        renderer.update_scene(data, cam)
        renderer.disable_depth_rendering()
        renderer.render()
        renderer.enable_depth_rendering()
        renderer.render()


def step_costs(steps: int) -> list[tuple[str, float, int]]:
    rows = []
    for mode in MODES:
        env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup", perception=mode, disable_env_checker=True)
        obs, _ = env.reset(seed=0)
        action = np.append(obs["arm_qpos"], 1.0)
        rows.append((mode, _best(partial(unwrap(env).step, action), steps), _nbytes(obs)))
        env.close()
    return rows


def render_costs(frames: int) -> list[tuple[str, float, float, float]]:
    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup", perception="vision+masks", disable_env_checker=True)
    u = unwrap(env)
    u.reset(seed=0)
    rows = []
    for w, h in SIZES:
        plain = _best(partial(u.camera_observation, TWO_VIEWS, w, h, masks=False), frames)
        masked = _best(partial(u.camera_observation, TWO_VIEWS, w, h, masks=True), frames)
        bare = mujoco.Renderer(u.model, h, w)
        rows.append((f"{w}x{h}", plain, masked, _best(partial(_bare_draws, bare, u.data), frames)))
        bare.close()
    env.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--frames", type=int, default=50)
    args = parser.parse_args()
    steps = step_costs(args.steps)
    renders = render_costs(args.frames)
    base = steps[0][1]
    lines = [
        "## Perception (`benchmarks/perception_cost.py`)",
        "",
        f"Command: `python -m benchmarks.perception_cost --steps {args.steps} --frames {args.frames}`; {machine()}; "
        "task alphabet_soup; default options (vision: agentview + sideview at 64x64 every step); best of 5 rounds.",
        "",
        "| perception | ms per `env.step` | x privileged | obs bytes per step |",
        "|---|---|---|---|",
        *[f"| `{mode}` | {t * 1e3:.2f} | {t / base:.1f} | {nbytes:,} |" for mode, t, nbytes in steps],
        "",
        "Camera keys of two views (`env.unwrapped.camera_observation`): one colour draw per view gives RGB and "
        "depth; masks add a segmentation draw. Bare `mujoco.Renderer` needs two draws for RGB + depth.",
        "",
        "| size | RGB + depth (ms) | + masks (ms) | bare `mujoco.Renderer` RGB + depth (ms) |",
        "|---|---|---|---|",
        *[f"| {size} | {p * 1e3:.1f} | {m * 1e3:.1f} | {r * 1e3:.1f} |" for size, p, m, r in renders],
    ]
    body = "\n".join(lines)
    write_section("perception_cost", body)
    print(body)


if __name__ == "__main__":
    main()
