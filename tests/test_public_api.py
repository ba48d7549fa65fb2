"""Agents use only ``vlcp_gym``'s public API (its package root and ``vlcp_gym.errors``), and the
modules that only read text load no MuJoCo."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import vlcp_gym

ROOT = Path(__file__).resolve().parents[1]
PUBLIC = {"vlcp_gym", "vlcp_gym.errors"}


def _internal_imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names if node.module == "vlcp_gym"]
        for name in names:
            if (
                name.split(".")[0] == "vlcp_gym"
                and name not in PUBLIC
                and name.removeprefix("vlcp_gym.") not in vlcp_gym.__all__
            ):
                found.add(name)
    return found


def test_agents_import_only_the_public_api():
    offenders = {
        str(path.relative_to(ROOT)): sorted(names)
        for path in sorted((ROOT / "agents").rglob("*.py"))
        if (names := _internal_imports(path))
    }
    assert offenders == {}, f"agents modules that read vlcp_gym internals: {offenders}"


def test_public_names_resolve():
    for name in vlcp_gym.__all__:
        assert getattr(vlcp_gym, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'LAYOUTS'"):
        vlcp_gym.LAYOUTS  # noqa: B018


@pytest.mark.parametrize("module", ["agents.reply", "agents.expert", "agents.scripted_coder", "vlcp_gym"])
def test_module_loads_no_mujoco(module):
    code = f"import sys, {module}; sys.exit('mujoco' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f"import {module} loaded mujoco\n{result.stderr[-2000:]}"


def test_moving_parts_names_the_parts_a_predicate_looks_at():
    from vlcp_gym.errors import UnknownPartError

    fixtures = {"kitchen_table": "kitchen_table", "wooden_cabinet_1": "wooden_cabinet"}
    drawers = vlcp_gym.moving_parts(fixtures, "wooden_cabinet_1")
    assert {p.name for p in drawers} == {"top_drawer", "middle_drawer", "bottom_drawer"}
    (inside,) = vlcp_gym.moving_parts(fixtures, "wooden_cabinet_1_top_region")
    assert inside == vlcp_gym.MovingPart("wooden_cabinet_1_top_drawer", "wooden_cabinet_1", "top_drawer", "drawer")
    with pytest.raises(UnknownPartError, match="neither a fixture nor a region"):
        vlcp_gym.moving_parts(fixtures, "kitchen_table_front_region")
