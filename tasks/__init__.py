"""Task definitions: what each task is, as data.

The LIBERO facts (names, instructions, fixtures, objects, initial placements and goals)
live in ``libero_tasks.json`` beside this file; a :class:`TaskSpec` is one task read
from it. Scene geometry (where a region is) belongs to the scene layouts of
``vlcp_gym``; a task only names regions.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

Predicate = tuple[str, ...]
"""A ground predicate, e.g. ``("In", "alphabet_soup_1", "basket_1_contain_region")``."""

FAMILIES = ("ObjectPicks", "Kitchen", "LivingRoom", "Study", "Long", "Goal", "Spatial")
"""Task families: LIBERO-Object, the Kitchen, Living Room and Study scenes of LIBERO-90, and
LIBERO-10 (``Long``), LIBERO-Goal and LIBERO-Spatial."""
OPENING_HEADS = ("Open", "Turnon", "TurnOn")
"""Predicate heads that hold when a moving part is at its open end (LIBERO spells the knob's both ways)."""
CLOSING_HEADS = ("Close", "Turnoff", "TurnOff")
"""Predicate heads that hold when a moving part is at its closed end."""
ARTICULATED_HEADS = OPENING_HEADS + CLOSING_HEADS
"""Every predicate head about a fixture's moving part; ``vlcp_gym.articulation.BUILDERS`` has a builder for each."""


@dataclass(frozen=True)
class TaskSpec:
    """One task.

    Attributes:
        name: the LIBERO task name, e.g. ``pick_up_the_alphabet_soup_and_place_it_in_the_basket``.
        alias: a short id, e.g. ``alphabet_soup`` or ``kitchen3_turn_on_stove``.
        family: one of :data:`FAMILIES`.
        scene: the scene layout, e.g. ``FLOOR``, ``KITCHEN_SCENE3`` or ``LIBERO_GOAL_TABLE``.
        instruction: the natural-language goal.
        fixtures: instance name -> fixture category (``{"floor": "floor"}``).
        objects: instance name -> object category (``{"basket_1": "basket"}``).
        init: placement predicates, e.g. ``("On", "milk_1", "floor_other_object_region_2")``.
        goal: the conjunction of goal predicates.
        vlcp57: whether the task is in the paper-sized 57-task sweep.
    """

    name: str
    alias: str
    family: str
    scene: str
    instruction: str
    fixtures: dict[str, str]
    objects: dict[str, str]
    init: tuple[Predicate, ...]
    goal: tuple[Predicate, ...]
    vlcp57: bool


def predicate_name(predicate: Predicate) -> str:
    """``("In", "a", "b")`` -> ``"In(a, b)"``: how a goal predicate is named (``info["predicates"]``, prompts)."""
    return f"{predicate[0]}({', '.join(predicate[1:])})"


def parse_predicates(text: str) -> tuple[Predicate, ...]:
    """``"(And (In a b) (On c d))"`` -> ``(("In", "a", "b"), ("On", "c", "d"))``."""
    atoms = re.findall(r"\(([A-Za-z]+)((?:\s+[^\s()]+)+)\)", text)
    return tuple((head, *args.split()) for head, args in atoms if head != "And")


_FILLER = {"the", "and", "it", "up", "of", "a", "to", "on", "in", "at", "its"}
_SCENE_PREFIX = {"KITCHEN": "kitchen", "LIVING_ROOM": "living", "STUDY": "study"}
_SPATIAL = re.compile(r"pick_up_the_black_bowl_(?P<where>.+)_and_place_it_on_the_plate")


def _alias(raw: dict) -> str:
    """Object Picks: the target object (``ketchup``); scene tasks: the scene number and
    the name's content words (``living1_pick_ketchup_put_basket``), ``long_`` before it for
    LIBERO-10; Goal: ``goal_`` and the content words (``goal_put_bowl_plate``); Spatial:
    ``spatial_`` and where the bowl stands (``spatial_next_to_ramekin``)."""
    if raw["family"] == "ObjectPicks":
        target = parse_predicates(raw["goal"])[0][1]
        return raw["objects"][target]
    if raw["family"] == "Spatial" and (spatial := _SPATIAL.fullmatch(raw["name"])):
        return "spatial_" + "_".join(w for w in spatial["where"].split("_") if w not in ("the", "and"))
    if raw["family"] == "Goal":
        return "goal_" + "_".join(w for w in raw["name"].split("_") if w not in _FILLER)
    match = re.match(r"([A-Z_]+)_SCENE(\d+)_(.*)", raw["name"])
    if match is None or match.group(1) not in _SCENE_PREFIX:
        return raw["name"]
    words = [w for w in match.group(3).split("_") if w not in _FILLER]
    prefix = "long_" if raw["family"] == "Long" else ""
    return f"{prefix}{_SCENE_PREFIX[match.group(1)]}{match.group(2)}_" + "_".join(words)


@cache
def all_tasks() -> tuple[TaskSpec, ...]:
    """Every task of the families, in the order of ``libero_tasks.json``."""
    raw_tasks = json.loads((Path(__file__).with_name("libero_tasks.json")).read_text())["tasks"]
    return tuple(
        TaskSpec(
            name=raw["name"],
            alias=_alias(raw),
            family=raw["family"],
            scene=raw["scene"],
            instruction=raw["instruction"],
            fixtures=dict(raw["fixtures"]),
            objects=dict(raw["objects"]),
            init=parse_predicates(" ".join(raw["init"])),
            goal=parse_predicates(raw["goal"]),
            vlcp57=bool(raw["vlcp57"]),
        )
        for raw in raw_tasks
        if raw["family"] in FAMILIES
    )
