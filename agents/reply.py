"""Parse a model's reply under the output contract into one control program and skills.

The contract: the reply holds fenced ``python`` blocks, each preceded on the line before
by a header comment naming where it goes (the header may also be the block's first
line): exactly one ``# control`` block that defines ``control(obs, J)``, and zero or more
``# skills/<snake_case_name>.py`` blocks. Prose around the blocks is ignored.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field

from skills_lib.library import SkillNameError, validate_skill_name

_FENCE = re.compile(r"```[ \t]*(?:python|py)?[ \t]*\n(.*?)```", re.DOTALL | re.IGNORECASE)
_HEADER = re.compile(r"^\s*#\s*(control|skills/\S*)\s*$", re.IGNORECASE)


class ReplyError(ValueError):
    """A reply that breaks the output contract; the message is shown to the model."""


class NoControlBlockError(ReplyError):
    pass


class MultipleControlBlocksError(ReplyError):
    pass


class CodeSyntaxError(ReplyError):
    pass


class MissingControlFunctionError(ReplyError):
    pass


class BadSkillNameError(ReplyError):
    pass


@dataclass(frozen=True)
class ControlReply:
    """A reply that follows the contract: the control source and ``{skill name: source}``."""

    control: str
    skills: dict[str, str] = field(default_factory=dict)


def _header_of(text: str, start: int, body: str) -> tuple[str | None, str]:
    """The block's header (from the line before the fence, or its own first line) and its body."""
    before = text[:start].rstrip("\n").rsplit("\n", 1)[-1]
    match = _HEADER.match(before)
    if match:
        return match.group(1), body
    first, _, rest = body.partition("\n")
    match = _HEADER.match(first)
    if match:
        return match.group(1), rest
    return None, body


def _compile(source: str, where: str) -> ast.Module:
    try:
        return ast.parse(source, filename=where)
    except SyntaxError as e:
        line = (e.text or "").strip()
        raise CodeSyntaxError(f"{where} has a syntax error at line {e.lineno}: {e.msg}: {line!r}") from e


def _skill_name(header: str) -> str:
    rel = header[len("skills/") :]
    if not rel.endswith(".py"):
        raise BadSkillNameError(f"skill header '# {header}' must name a file 'skills/<snake_case_name>.py'")
    stem = rel[: -len(".py")]
    if "/" in stem or "\\" in stem or stem.startswith("."):
        raise BadSkillNameError(
            f"skill header '# {header}' names a path outside the library; use '# skills/<snake_case_name>.py'"
        )
    try:
        return validate_skill_name(stem)
    except SkillNameError as e:
        raise BadSkillNameError(str(e)) from e


def parse_reply(text: str) -> ControlReply:
    """The :class:`ControlReply` of ``text``, or a :class:`ReplyError` saying what is wrong."""
    controls: list[str] = []
    skills: dict[str, str] = {}
    for match in _FENCE.finditer(text):
        header, body = _header_of(text, match.start(), match.group(1))
        if header is None:
            continue
        if header.lower() == "control":
            controls.append(body)
            continue
        name = _skill_name(header)
        if name in skills:
            raise BadSkillNameError(f"skills/{name}.py appears twice in the reply; send each skill once")
        _compile(body, f"skills/{name}.py")
        skills[name] = body
    if not controls:
        raise NoControlBlockError(
            "the reply has no '# control' block: put '# control' on the line before a ```python fence "
            "that defines control(obs, J)"
        )
    if len(controls) > 1:
        raise MultipleControlBlocksError(
            f"the reply has {len(controls)} '# control' blocks; send exactly one (merge the phases into one control)"
        )
    tree = _compile(controls[0], "the control block")
    defines = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "control"]
    if not defines:
        raise MissingControlFunctionError("the control block does not define a top-level function control(obs, J)")
    if len(defines[-1].args.args) < 2 and defines[-1].args.vararg is None:
        raise MissingControlFunctionError("control must take two arguments: def control(obs, J)")
    return ControlReply(control=controls[0], skills=skills)
