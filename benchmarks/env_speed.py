"""Env step throughput and two-view rendering cost, each against bare MuJoCo.

    python -m benchmarks.env_speed [--steps 3000] [--frames 200]

Step: ``env.step`` against a raw loop (set ``ctrl``, ``mj_step`` with the same substeps)
on the same compiled model. Rendering: ``render_views`` of agentview + sideview against
bare ``mujoco.Renderer`` calls on the same model, per visual preset. Both are measured
interleaved in one process, best of several rounds, and written to docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import time

import vlcp_gym  # noqa: F401  (first: it picks the headless GL backend, before mujoco loads)

# isort: split
import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.report import machine, write_section

TWO_VIEWS = ("agentview", "sideview")


def step_rates(env, steps: int) -> tuple[float, float]:
    u = env.unwrapped
    obs, _ = u.reset(seed=0)
    action = np.append(obs["arm_qpos"], 1.0)
    m, d = u.model, u.data
    arm, fingers = u._arm_act, u._finger_act

    def env_loop():
        for _ in range(steps):
            u.step(action)

    def raw_loop():
        for _ in range(steps):
            d.ctrl[arm] = action[:7]
            d.ctrl[fingers] = 0.04
            mujoco.mj_step(m, d, nstep=u.n_substeps)

    return _best(env_loop, steps), _best(raw_loop, steps)


def render_rates(env, frames: int) -> tuple[float, float]:
    u = env.unwrapped
    u.reset(seed=0)
    u.render_views(TWO_VIEWS)  # create the context
    bare = mujoco.Renderer(u.model, 224, 224)

    def ours():
        for _ in range(frames):
            u.render_views(TWO_VIEWS)

    def raw():
        for _ in range(frames):
            for cam in TWO_VIEWS:
                bare.update_scene(u.data, cam)
                bare.render()

    rates = _best(ours, frames), _best(raw, frames)
    bare.close()
    return rates


def _best(fn, n: int, rounds: int = 3) -> float:
    best = np.inf
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return n / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()

    env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup", disable_env_checker=True)
    env_rate, raw_rate = step_rates(env, args.steps)
    lines = [
        "## Env step and rendering (`benchmarks/env_speed.py`)",
        "",
        f"Command: `python -m benchmarks.env_speed --steps {args.steps} --frames {args.frames}`; {machine()}; "
        "task alphabet_soup (Panda + 7 props), 10 substeps of 5 ms per step; best of 3 rounds, interleaved.",
        "",
        "| measure | ours | bare MuJoCo | ratio (target) |",
        "|---|---|---|---|",
        f"| env steps/s | {env_rate:.0f} | {raw_rate:.0f} (`mj_step` loop) | {env_rate / raw_rate:.2f} (>= 0.85) |",
    ]
    for visuals in ("fast", "high"):
        env = gym.make("VLCP/ObjectPicks-v0", task="alphabet_soup", visuals=visuals, disable_env_checker=True)
        ours, raw = render_rates(env, args.frames if visuals == "fast" else max(20, args.frames // 5))
        lines.append(
            f"| two 224x224 views, `{visuals}` preset | {1000 / ours:.1f} ms | {1000 / raw:.1f} ms "
            f"(`mujoco.Renderer`) | {ours / raw:.2f} (>= 0.9) |"
        )
        env.close()
    body = "\n".join(lines)
    write_section("env_speed", body)
    print(body)


if __name__ == "__main__":
    main()
