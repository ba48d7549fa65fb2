"""Run one episode of a task with the scripted expert and save the camera views as PNG.

    python examples/run_episode.py [--task alphabet_soup] [--seed 0] [--out out/episode]

Writes ``reset_<camera>.png`` and ``final_<camera>.png`` for every camera and prints the
outcome.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym  # noqa: E402
import imageio.v3 as iio  # noqa: E402

import vlcp_gym  # noqa: F401  (registers the envs, picks a headless GL backend)
from agents import ScriptedExpert, run_policy_episode  # noqa: E402
from vlcp_gym.task_lookup import resolve_task  # noqa: E402


def save_views(env: gym.Env, out: Path, prefix: str) -> None:
    for camera, image in env.unwrapped.render_views().items():
        iio.imwrite(out / f"{prefix}_{camera}.png", image)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="alphabet_soup", help="task id (LIBERO name or alias)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/episode"))
    args = parser.parse_args()

    task = resolve_task(args.task)
    env = gym.make(f"VLCP/{task.family}-v0", task=task.name, render_mode="rgb_array")
    args.out.mkdir(parents=True, exist_ok=True)
    expert = ScriptedExpert(env.unwrapped.task)

    env.reset(seed=args.seed)
    save_views(env, args.out, "reset")
    result = run_policy_episode(env, expert, seed=args.seed)
    save_views(env, args.out, "final")
    print(f"task: {task.name}\ninstruction: {result.info['instruction']}")
    print(f"success: {result.success} after {result.steps} steps; predicates: {result.info['predicates']}")
    print(f"views saved under {args.out}/")


if __name__ == "__main__":
    main()
