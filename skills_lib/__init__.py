"""Motion primitives (numpy only) and the on-disk skill library.

``skills_lib/skills/`` is the ``skills`` package that control code imports
(``from skills.motion import move_to_target``): the seed skills shipped here, extended by
the learned skills of a library directory. Nothing here imports mujoco or ``vlcp_gym``:
generated programs see exactly what these files document.
"""

from pathlib import Path

SEED_SKILLS_DIR = Path(__file__).with_name("skills")
"""Folder of the seed skill modules (the ``skills`` package)."""
PAPER_SKILLS_DIR = Path(__file__).with_name("paper_skills")
"""Source of the paper protocol's seed modules (laid out as ``skills`` by ``agents.protocols``)."""
