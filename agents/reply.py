"""Parse a model's reply under the output contract into one control program and skills.

The contract: the reply holds fenced ``python`` blocks (```` ```python ````, ```` ```py ````,
```` ```python3 ```` or a bare ```` ``` ````), each preceded on the line before by a header
comment naming where it goes (the header may also be the block's first line): exactly
one ``# control`` block that defines ``control(obs, J)``, and zero or more
``# skills/<snake_case_name>.py`` blocks. Prose around the blocks is ignored, and so are
fenced blocks of other languages (```` ```text ````, ```` ```json ````, ```` ```bash ````...).

A reply is untrusted input: it is at most :data:`MAX_REPLY_CHARS` long, parsed in one
pass over its lines, and whatever it holds, :func:`parse_reply` raises nothing but a
:class:`ReplyError`.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field

from skills_lib.library import SkillNameError, validate_skill_name
from vlcp_gym.errors import VLCPError

MAX_REPLY_CHARS = 256 * 1024
"""Longest reply parsed (and kept in the history); a longer one is rejected."""
MAX_MESSAGE_CHARS = 4096
"""Error messages of a rejected reply are cut to this many characters."""
PYTHON_FENCES = frozenset({"", "python", "py", "python3", "py3"})
_FENCE = re.compile(r"^[ \t]*(```+)[ \t]*([^\s`]*)[^`]*$")
"""An opening fence: three or more backticks and an info string; it closes at a run as long (CommonMark)."""
_HEADER = re.compile(r"^\s*#\s*(control|skills/\S*)\s*$", re.IGNORECASE)


class ReplyError(VLCPError, ValueError):
    """A reply that breaks the output contract; the message is shown to the model."""

    def __init__(self, message: str = ""):
        message = str(message)
        if len(message) > MAX_MESSAGE_CHARS:
            message = message[: MAX_MESSAGE_CHARS // 2] + " [...] " + message[-MAX_MESSAGE_CHARS // 2 :]
        super().__init__(message)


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


class ReplyTooLargeError(ReplyError):
    pass


class BadReplyTextError(ReplyError):
    """The reply is not text that can be parsed (not a string, or not valid Unicode)."""


@dataclass(frozen=True)
class ControlReply:
    """A reply that follows the contract: the control source and ``{skill name: source}``."""

    control: str
    skills: dict[str, str] = field(default_factory=dict)


def bounded_reply_text(text: object, limit: int = MAX_REPLY_CHARS) -> str:
    """``text`` fit to keep (history, logs): valid UTF-8 and at most ``limit`` characters plus a note."""
    text = text if isinstance(text, str) else repr(text)
    if len(text) > limit:
        text = text[:limit] + f"\n[... {len(text) - limit} more characters cut: the reply was too long ...]"
    return text.encode("utf-8", "replace").decode("utf-8")


def _blocks(text: str) -> list[tuple[str | None, str]]:
    """``(header or None, body)`` of every python fenced block, in one pass over the lines."""
    lines = text.split("\n")
    out: list[tuple[str | None, str]] = []
    prev = ""  # the last non-blank line outside a block
    i, n = 0, len(lines)
    while i < n:
        line = lines[i]
        fence = _FENCE.match(line) if "```" in line else None
        if fence is None:
            if line.strip():
                prev = line
            i += 1
            continue
        ticks, lang = fence.group(1), fence.group(2).lower()
        j = i + 1
        while j < n and ticks not in lines[j]:
            j += 1
        body = lines[i + 1 : j]
        if j < n and not lines[j].lstrip().startswith(ticks):  # code, then the closing fence on its line
            body.append(lines[j][: lines[j].index(ticks)])
        if lang in PYTHON_FENCES:
            match = _HEADER.match(prev)
            if match:
                out.append((match.group(1), "\n".join(body) + "\n"))
            elif body and (header := _HEADER.match(body[0])):
                out.append((header.group(1), "\n".join(body[1:]) + "\n"))
            else:
                out.append((None, ""))
        prev = ""
        i = j + 1
    return out


def _compile(source: str, where: str) -> ast.Module:
    try:
        return ast.parse(source, filename=where)
    except SyntaxError as e:
        line = (e.text or "").strip()
        if len(line) > 200:
            line = line[:200] + "..."
        raise CodeSyntaxError(f"{where} has a syntax error at line {e.lineno}: {e.msg}: {line!r}") from None
    except (RecursionError, MemoryError) as e:
        raise CodeSyntaxError(
            f"{where} is too deeply nested to compile ({type(e).__name__}); write it as several simple statements"
        ) from None
    except (ValueError, TypeError, OverflowError) as e:
        raise CodeSyntaxError(f"{where} cannot be compiled: {e}") from None


def _skill_name(header: str) -> str:
    shown = header if len(header) <= 120 else header[:120] + "..."
    rel = header[len("skills/") :]
    if not rel.endswith(".py"):
        raise BadSkillNameError(f"skill header '# {shown}' must name a file 'skills/<snake_case_name>.py'")
    stem = rel[: -len(".py")]
    if "/" in stem or "\\" in stem or stem.startswith("."):
        raise BadSkillNameError(
            f"skill header '# {shown}' names a path outside the library; use '# skills/<snake_case_name>.py'"
        )
    try:
        return validate_skill_name(stem)
    except SkillNameError as e:
        raise BadSkillNameError(str(e)) from None


def _parse(text: str) -> ControlReply:
    if not isinstance(text, str):
        raise BadReplyTextError(f"the reply is not text (it is {type(text).__name__})")
    if len(text) > MAX_REPLY_CHARS:
        raise ReplyTooLargeError(
            f"the reply has {len(text)} characters, more than the {MAX_REPLY_CHARS} allowed; send only the code blocks"
        )
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as e:
        raise BadReplyTextError(f"the reply is not valid Unicode text ({e.reason} at character {e.start})") from None
    controls: list[str] = []
    skills: dict[str, str] = {}
    for header, body in _blocks(text):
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


def parse_reply(text: str) -> ControlReply:
    """The :class:`ControlReply` of ``text``, or a :class:`ReplyError` saying what is wrong (never another error)."""
    try:
        return _parse(text)
    except ReplyError:
        raise
    except Exception as e:  # noqa: BLE001 - untrusted input must not raise anything else
        raise BadReplyTextError(f"the reply could not be parsed ({type(e).__name__}: {str(e)[:200]})") from None
