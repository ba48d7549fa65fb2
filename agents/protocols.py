"""Protocols: everything the model is given, fixed by one named object.

A protocol decides the seed API that control code can import, the observation keys that
``control(obs, J)`` receives, the state fields in the prompt, and the worked examples
of Block A. Two exist:

* ``paper`` (the default): what the VLCP paper gives its model. One seed helper,
  ``move_to_target`` (a translational damped-least-squares step), the gripper
  constants, ``J`` the 3x7 translational Jacobian, the poses of the task-relevant
  objects only (those the goal names: distractors appear in the images only), a single
  success flag, and three single-phase examples. Nothing that plans a grasp, a phase
  sequence, an orientation or a retry can be imported.
* ``full``: this project's richer seed skills (``PickPlace``, ``HandleMove``,
  orientation control), the rotational Jacobian, every object and the per-predicate
  goal status.

``docs/protocols.md`` tables both, with the paper's section for each ``paper`` row.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skills_lib import PAPER_SKILLS_DIR, SEED_SKILLS_DIR
from vlcp_gym.errors import VLCPError

PROMPTS_DIR = Path(__file__).with_name("prompts")
DEFAULT_PROTOCOL = "paper"
FILTERED_DICTS = (
    "objects",
    "object_extents",
    "fixtures",
    "fixture_sites",
    "fixture_extents",
    "fixture_parts",
    "fixture_regions",
    "regions",
    "masks",
)
"""Observation dicts keyed by an object, fixture or region name: filtered to the task-relevant ones."""
_MISSING_MODULE = re.compile(r"No module named '(?:skills\.)?([a-z0-9_]+)'")


class UnknownProtocolError(VLCPError, ValueError):
    """A protocol name that is not one of :data:`PROTOCOLS`."""


@dataclass(frozen=True)
class Protocol:
    """What the model is given (see the module docstring).

    Attributes:
        name: ``paper`` or ``full``.
        seed_dir: folder of the seed modules that control code imports as ``skills.*``.
        extra_seed_modules: modules of ``skills_lib/skills`` added to ``seed_dir``'s.
        hidden_obs_keys: observation keys that ``control`` never receives.
        relevant_objects_only: ``obs`` and the prompt hold only the objects and fixtures
            that the goal names.
        goal_predicates: the prompt's state lists each goal predicate's value (else only
            the success flag).
        examples_dir: the worked single-phase examples of Block A.
        obs_notes: per observation key, what this protocol adds to its description.
    """

    name: str
    seed_dir: Path
    extra_seed_modules: tuple[str, ...] = ()
    hidden_obs_keys: frozenset[str] = frozenset()
    relevant_objects_only: bool = False
    goal_predicates: bool = True
    examples_dir: Path = PROMPTS_DIR / "examples_full"
    obs_notes: dict[str, str] = field(default_factory=dict, hash=False)

    # ------------------------------------------------------------------ seed skills
    def seed_files(self) -> dict[str, Path]:
        """Module name -> source file of every seed module, sorted by name."""
        files = {p.stem: p for p in self.seed_dir.glob("*.py") if p.stem != "__init__"}
        for name in self.extra_seed_modules:
            path = SEED_SKILLS_DIR / f"{name}.py"
            if path.exists():
                files[name] = path
        return dict(sorted(files.items()))

    def seed_module_names(self) -> frozenset[str]:
        return frozenset(self.seed_files())

    def seed_root(self) -> Path:
        """The folder that holds this protocol's ``skills`` package (put it on ``sys.path``).

        ``full`` uses ``skills_lib`` itself; ``paper`` is laid out once per content in the
        temp directory (read-only for the sandbox: nothing writes there after creation).
        """
        if self.seed_dir == SEED_SKILLS_DIR and not self.extra_seed_modules:
            return SEED_SKILLS_DIR.parent
        files = self.seed_files()
        digest = hashlib.sha256()
        for name, path in files.items():
            digest.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
        root = Path(tempfile.gettempdir()) / f"vlcp-seeds-{self.name}-{digest.hexdigest()[:12]}"
        if not (root / "skills").is_dir():
            staging = Path(tempfile.mkdtemp(prefix=f".vlcp-seeds-{self.name}-", dir=root.parent))
            package = staging / "skills"
            package.mkdir()
            (package / "__init__.py").write_text(f'"""Seed skills of the {self.name} protocol."""\n')
            for name, path in files.items():
                shutil.copyfile(path, package / f"{name}.py")
            try:
                os.rename(staging, root)
            except OSError:  # another process laid it out first: identical content
                shutil.rmtree(staging, ignore_errors=True)
        return root

    def import_hint(self, error: str) -> str | None:
        """What to tell the model when ``error`` is an import of a module it does not have."""
        match = _MISSING_MODULE.search(error)
        if match is None or match.group(1) in self.seed_module_names():
            return None
        module = match.group(1)
        seeds = ", ".join(f"skills.{m}" for m in sorted(self.seed_module_names()))
        where = (
            f"skills.{module} belongs to the 'full' protocol only; "
            if module in FULL.seed_module_names()
            else f"there is no module skills.{module}; "
        )
        return (
            f"{where}under the '{self.name}' protocol the seed modules are {seeds}, plus the learned skills "
            "of Block B. Write what you need as a `# skills/<name>.py` block."
        )

    # ------------------------------------------------------------------ observation
    def obs_filter(self, relevant: Iterable[str] | None) -> ObsFilter:
        """The filter that turns an env observation into what ``control`` receives."""
        return ObsFilter(
            self.hidden_obs_keys, frozenset(relevant) if self.relevant_objects_only and relevant is not None else None
        )


class ObsFilter:
    """Drops hidden keys and, with ``relevant`` set, every name that the goal does not name.

    The kept sub-keys are worked out once per observation layout, so a step costs one
    dict comprehension.
    """

    def __init__(self, hidden: frozenset[str], relevant: frozenset[str] | None):
        self.hidden, self.relevant = hidden, relevant
        self._keep: dict[str, tuple[str, ...]] = {}
        self._keep_masks: dict[str, tuple[str, ...]] = {}
        self._layout: tuple | None = None

    def _is_relevant(self, name: str) -> bool:
        assert self.relevant is not None
        return name in self.relevant or any(name.startswith(r + "_") for r in self.relevant)

    def __call__(self, obs: dict[str, Any]) -> dict[str, Any]:
        if self.relevant is None:
            return {k: v for k, v in obs.items() if k not in self.hidden} if self.hidden else obs
        layout = tuple((k, tuple(v) if isinstance(v, dict) else None) for k, v in obs.items())
        if layout != self._layout:
            self._layout = layout
            self._keep = {
                k: tuple(s for s in obs[k] if self._is_relevant(s))
                for k in FILTERED_DICTS
                if isinstance(obs.get(k), dict) and k != "masks"
            }
            masks = obs.get("masks") or {}
            self._keep_masks = {cam: tuple(n for n in m if self._is_relevant(n)) for cam, m in masks.items()}
        out = {}
        for key, value in obs.items():
            if key in self.hidden:
                continue
            keep = self._keep.get(key)
            if key == "masks":  # camera -> instance -> mask: keep every camera, filter the instances
                out[key] = {cam: {n: value[cam][n] for n in names} for cam, names in self._keep_masks.items()}
            else:
                out[key] = value if keep is None else {s: value[s] for s in keep}
        return out


def relevant_names(
    goal: Iterable[tuple[str, ...]],
    objects: dict[str, str],
    fixtures: Iterable[str],
    init: Iterable[tuple[str, ...]] = (),
) -> frozenset[str]:
    """Object and fixture instances that the goal predicates name (a region names its owner), and
    what a named object starts in or on (a bowl in a drawer makes the cabinet relevant)."""
    objects = dict(objects)
    fixtures = list(fixtures)
    instances = sorted({*objects, *fixtures}, key=len, reverse=True)
    surfaces = {f for f in fixtures if f.endswith(("table", "floor"))}

    def owner(arg: str) -> set[str]:
        found = next((n for n in instances if arg == n or arg.startswith(n + "_")), None)
        return set() if found is None else {found}

    names: set[str] = set()
    for predicate in goal:
        for arg in predicate[1:]:
            names |= owner(arg)
            if arg not in instances:  # a region named after an object beside it: "table_plate_left_region"
                names.update(n for n, category in objects.items() if f"_{category}_" in f"_{arg}_")
    for predicate in init:
        if len(predicate) > 2 and predicate[1] in names:
            names |= owner(predicate[2]) - surfaces
    return frozenset(names)


_RELEVANT_NOTE = "only the objects that the goal names; the others appear in the images only"
FULL = Protocol(name="full", seed_dir=SEED_SKILLS_DIR)
PAPER = Protocol(
    name="paper",
    seed_dir=PAPER_SKILLS_DIR,
    extra_seed_modules=("vision",),
    hidden_obs_keys=frozenset({"ee_jacobian_rot"}),
    relevant_objects_only=True,
    goal_predicates=False,
    examples_dir=PROMPTS_DIR / "examples_paper",
    obs_notes={
        "objects": _RELEVANT_NOTE,
        "object_extents": _RELEVANT_NOTE,
        "fixtures": "only the fixtures that the goal names",
        "fixture_sites": "only the fixtures that the goal names",
        "fixture_extents": "only the fixtures that the goal names",
        "fixture_parts": "only the moving parts of the fixtures that the goal names",
        "fixture_regions": "only the regions of the fixtures that the goal names",
        "regions": "only the regions of what the goal names",
    },
)
PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (PAPER, FULL)}


def get_protocol(protocol: str | Protocol | None) -> Protocol:
    """The protocol named ``protocol`` (``None``: the default, ``paper``)."""
    if isinstance(protocol, Protocol):
        return protocol
    name = DEFAULT_PROTOCOL if protocol is None else protocol
    if name not in PROTOCOLS:
        raise UnknownProtocolError(
            f"protocol {name!r} is not one of {sorted(PROTOCOLS)}; "
            "use 'paper' (the paper's seed API and observation) or 'full'"
        )
    return PROTOCOLS[name]
