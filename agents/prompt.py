"""The request: system Blocks A/B/C, the truncated history and the live user turn.

Static content comes first so that provider-side prompt caching hits: Block A (robot and
environment docs, seed-skill sources, three worked examples) never changes; Block B (the
learned skills) changes only when a skill is written; Block C pins the goal. With cache
markers on, breakpoints sit on Block A, on Block C and on the last assistant turn (three
of the four that Anthropic allows). History copies of a turn keep no images and no prose
that points at images.
"""

from __future__ import annotations

import base64
import io
import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from skills_lib import SEED_SKILLS_DIR
from skills_lib.library import MAX_LISTED, SkillLibrary

PROMPTS_DIR = Path(__file__).with_name("prompts")
EXAMPLES_DIR = PROMPTS_DIR / "examples"
VIEWS = ("agentview", "sideview")
"""The two fixed cameras whose images the model sees."""
HISTORY_PAIRS = 20
CACHE = {"type": "ephemeral"}


def _fenced(header: str, source: str) -> str:
    return f"# {header}\n```python\n{source.rstrip()}\n```"


def seed_skills_text() -> str:
    files = sorted(p for p in SEED_SKILLS_DIR.glob("*.py") if p.stem != "__init__")
    return "\n\n".join(_fenced(f"skills/{p.stem}.py", p.read_text()) for p in files)


def example_files() -> list[Path]:
    """The worked single-phase control examples of Block A (each a valid control block)."""
    return sorted(EXAMPLES_DIR.glob("*.py"))


def examples_text() -> str:
    parts = []
    for i, path in enumerate(example_files(), 1):
        source = path.read_text()
        title = source.split('"""')[1].strip() if source.startswith('"""') else path.stem
        parts.append(f"### Example {i}: {title}\n\n{_fenced('control', source)}")
    return "\n\n".join(parts)


@cache
def block_a(call_time_limit_s: float) -> str:
    """Robot and environment documentation, seed skills and examples (static)."""
    text = (PROMPTS_DIR / "block_a.md").read_text()
    return (
        text.replace("{call_time_limit_ms}", f"{call_time_limit_s * 1e3:.0f}")
        .replace("{seed_skills}", seed_skills_text())
        .replace("{examples}", examples_text())
    )


def block_b(library: SkillLibrary | None) -> str:
    """The learned skills, newest first, at most ``MAX_LISTED``, verbatim."""
    listing = library.listing(MAX_LISTED) if library is not None else []
    if not listing:
        return "## Learned skills\nThe skill library is empty: only the seed skills exist so far."
    total = len(library.names())
    head = f"## Learned skills ({len(listing)} of {total}, newest first), importable as `skills.<name>`"
    return "\n\n".join([head, *(_fenced(f"skills/{name}.py", src) for name, src in listing)])


def block_c(task_id: str, instruction: str) -> str:
    """The goal pin: in the system prompt so that it survives history truncation."""
    return f"## Your task\nTask id: {task_id}\nGoal: {instruction}"


def png_bytes(image: np.ndarray) -> bytes:
    import imageio.v3 as iio

    buf = io.BytesIO()
    iio.imwrite(buf, np.asarray(image, dtype=np.uint8), extension=".png")
    return buf.getvalue()


def data_url(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode()


@dataclass
class Segment:
    """A piece of a user turn: text, image-pointing prose (``image_prose``) or an image."""

    kind: str  # "text" | "image_prose" | "image"
    text: str = ""
    png: bytes = b""
    name: str = ""


@dataclass
class UserTurn:
    """A live user turn; :meth:`content` for the request, :meth:`history_text` for history."""

    segments: list[Segment] = field(default_factory=list)

    def text(self, text: str) -> None:
        self.segments.append(Segment("text", text))

    def images(self, caption: str, pngs: dict[str, bytes], prefix: str) -> None:
        self.segments.append(Segment("image_prose", caption))
        for view, png in pngs.items():
            self.segments.append(Segment("image", png=png, name=f"{prefix}_{view}"))

    def content(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for seg in self.segments:
            if seg.kind == "image":
                out.append({"type": "image_url", "image_url": {"url": data_url(seg.png)}})
            else:
                out.append({"type": "text", "text": seg.text})
        return out

    def history_text(self) -> str:
        return "\n\n".join(s.text for s in self.segments if s.kind == "text")

    def named_images(self) -> dict[str, bytes]:
        return {s.name: s.png for s in self.segments if s.kind == "image"}


@dataclass
class BlockReport:
    """What the previous block did, for the live turn."""

    start: int
    end: int
    images: dict[str, bytes]
    code: str | None
    actions: str
    errors: list[str]


def live_turn(step: int, horizon: int, k: int, images: dict[str, bytes], summary: dict, delta: dict,
              previous: BlockReport | None, errors: list[str]) -> UserTurn:
    """The user turn of one replan (the previous block, the state now, the request)."""
    turn = UserTurn()
    if previous is not None:
        turn.text(f"## Previous block: steps {previous.start}-{previous.end - 1}")
        turn.images("Images at the start of that block (agentview, then sideview):", previous.images, "previous")
        code = f"```python\n{previous.code.rstrip()}\n```" if previous.code else "(no program: the arm held still)"
        turn.text(f"Code that ran in that block:\n{code}\n\nIts actions:\n{previous.actions}")
    listed = "\n".join(f"- {e}" for e in errors) if errors else "none"
    turn.text(f"## Errors since the last replan\n{listed}")
    turn.text(f"## Now: step {step} of at most {horizon}")
    turn.images("Current images (agentview, then sideview):", images, "current")
    turn.text(
        "Numeric state (JSON):\n" + json.dumps(summary, separators=(",", ":"))
        + "\n\nChange since the last replan (JSON):\n" + json.dumps(delta, separators=(",", ":"))
    )
    last = min(step + k, horizon) - 1
    turn.text(
        f"Write the control for the next {last - step + 1} steps (steps {step}-{last}): one `# control` block "
        "defining control(obs, J), and optionally `# skills/<name>.py` blocks."
    )
    return turn


@dataclass
class History:
    """Past (user text, assistant text) pairs; at most ``limit``, oldest dropped first."""

    limit: int = HISTORY_PAIRS
    pairs: list[tuple[str, str]] = field(default_factory=list)

    def add(self, user_text: str, assistant_text: str) -> None:
        self.pairs.append((user_text, assistant_text))
        del self.pairs[: max(0, len(self.pairs) - self.limit)]


def build_messages(system: list[str], history: History, turn: UserTurn, cache_markers: bool) -> list[dict]:
    """Chat messages in OpenAI form (litellm converts them for other providers)."""
    blocks = [{"type": "text", "text": text} for text in system]
    if cache_markers:
        blocks[0]["cache_control"] = dict(CACHE)
        blocks[-1]["cache_control"] = dict(CACHE)
    messages: list[dict] = [{"role": "system", "content": blocks}]
    for i, (user, assistant) in enumerate(history.pairs):
        reply: dict[str, Any] = {"type": "text", "text": assistant}
        if cache_markers and i == len(history.pairs) - 1:
            reply["cache_control"] = dict(CACHE)
        messages += [{"role": "user", "content": user}, {"role": "assistant", "content": [reply]}]
    messages.append({"role": "user", "content": turn.content()})
    return messages


def wants_cache_markers(model: str) -> bool:
    """Explicit breakpoints for Anthropic-style models (and our offline ones); others cache alone."""
    m = model.lower()
    return any(s in m for s in ("anthropic", "claude", "vlcp/", "file/"))
