"""Render the agentview of every scene at reset, and every object alone, into one sheet.

    python scripts/contact_sheet.py [--out docs/scenes.png] [--size 224] [--seed 0]

Row by row: one tile per built scene of every family (its first task, reset with
``--seed``; every task of ``Spatial``, whose tasks are one scene in ten layouts), then one
close-up tile per object category and one per fixture category, each labelled. Every tile
is rendered at ``--size`` pixels so the sheet shows what a policy sees.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import vlcp_gym  # noqa: F401  (first: it picks the headless GL backend, before mujoco loads)

# isort: split
import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw  # noqa: E402

from tasks import FAMILIES  # noqa: E402
from vlcp_gym.fixtures import FixturePose, all_fixtures  # noqa: E402
from vlcp_gym.layouts import LAYOUTS  # noqa: E402
from vlcp_gym.objects import all_objects  # noqa: E402
from vlcp_gym.scene import SceneLayout, build_scene, look_at  # noqa: E402
from vlcp_gym.task_lookup import tasks_of  # noqa: E402

COLUMNS = 6
EVERY_LAYOUT = ("Spatial",)
"""Families whose every task is its own layout of one scene: a tile each."""


def scene_tiles(size: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """``(scene name, agentview image)`` for the first task of every built scene."""
    tiles, seen = [], set()
    for family in FAMILIES:
        for task in tasks_of(family):
            every_layout = family in EVERY_LAYOUT
            if (task.scene in seen and not every_layout) or task.scene not in LAYOUTS:
                continue
            seen.add(task.scene)
            env = gym.make(f"VLCP/{family}-v0", task=task.name, width=size, height=size)
            env.reset(seed=seed)
            label = task.alias if every_layout else task.scene
            tiles.append((label, env.unwrapped.render_views(("agentview",))["agentview"]))
            env.close()
    return tiles


def fixture_tiles(size: int) -> list[tuple[str, np.ndarray]]:
    """``(category, close-up image)`` of every fixture of the library, alone on a table."""
    tiles = []
    for category, model in all_fixtures().items():
        layout = SceneLayout(
            name="fixture",
            surface="table",
            regions={},
            placed_fixtures={"item": FixturePose(category, (0.15, 0.0), -0.5)},
        )
        spec = build_scene(layout, {})
        reach = max(model.half_extents) * 2 + 0.08
        target = (0.15, 0.0, model.half_extents[2])
        pos = (0.15 - 1.3 * reach, -0.9 * reach, model.half_extents[2] + 1.1 * reach)
        spec.worldbody.add_camera(name="closeup", pos=list(pos), quat=look_at(pos, target), fovy=45)
        m = spec.compile()
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        with mujoco.Renderer(m, size, size) as renderer:
            renderer.update_scene(d, "closeup")
            tiles.append((category, renderer.render()))
    return tiles


def object_tiles(size: int) -> list[tuple[str, np.ndarray]]:
    """``(category, close-up image)`` of every object of the library, on a table."""
    tiles = []
    for category, model in all_objects().items():
        spec = build_scene(LAYOUTS["LIVING_ROOM_SCENE1"], {"item": category})
        reach = max(model.half_extents) * 2 + 0.08
        target = (0.15, 0.0, model.half_extents[2])
        pos = (0.15 + 1.6 * reach, -0.5 * reach, model.half_extents[2] + 1.2 * reach)
        spec.worldbody.add_camera(name="closeup", pos=list(pos), quat=look_at(pos, target), fovy=40)
        m = spec.compile()
        d = mujoco.MjData(m)
        adr = m.jnt_qposadr[m.body("item").jntadr[0]]
        d.qpos[adr : adr + 7] = [0.15, 0.0, model.half_extents[2] + 0.001, np.cos(0.3), 0, 0, np.sin(0.3)]
        mujoco.mj_forward(m, d)
        with mujoco.Renderer(m, size, size) as renderer:
            renderer.update_scene(d, "closeup")
            tiles.append((category, renderer.render()))
    return tiles


def contact_sheet(tiles: list[tuple[str, np.ndarray]], size: int) -> Image.Image:
    rows = (len(tiles) + COLUMNS - 1) // COLUMNS
    label = 16
    sheet = Image.new("RGB", (COLUMNS * size, rows * (size + label)), "white")
    draw = ImageDraw.Draw(sheet)
    for i, (name, image) in enumerate(tiles):
        x, y = (i % COLUMNS) * size, (i // COLUMNS) * (size + label)
        sheet.paste(Image.fromarray(image), (x, y + label))
        draw.text((x + 4, y + 2), name, fill="black")
    return sheet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/scenes.png"))
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    tiles = scene_tiles(args.size, args.seed)
    tiles += [("", np.full((args.size, args.size, 3), 255, np.uint8))] * (-len(tiles) % COLUMNS)
    tiles += object_tiles(args.size)
    tiles += [("", np.full((args.size, args.size, 3), 255, np.uint8))] * (-len(tiles) % COLUMNS)
    tiles += fixture_tiles(args.size)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet(tiles, args.size).save(args.out)
    print(f"wrote {args.out} ({len(tiles)} tiles)")


if __name__ == "__main__":
    main()
