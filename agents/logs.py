"""Per-episode logs: one folder per replan and a JSON trace of every block boundary.

``<log_dir>/replan_<n>/`` holds ``request.json`` (messages and call arguments with
secrets redacted, images replaced by their file names), ``images/*.png``,
``response.txt``, ``control.py`` and ``skills/*.py`` (the code the reply carried),
``errors.json``, ``usage.json`` and, once the block has run, ``actions.txt``.
``<log_dir>/trace.json`` is rewritten at every boundary with what recovery analysis needs
(:class:`agents.trace.BoundaryRecord`); ``<log_dir>/episode.json`` holds the result.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from agents.trace import BoundaryRecord, ObjectFacts

SECRET = re.compile(
    r"(?:^|[_-])(?:api_?key|apikey|token|access_token|refresh_token|id_token|auth_token|session_token|secret"
    r"|client_secret|password|passwd|authorization|cookie|set_cookie|credentials?|private_key|access_key"
    r"|secret_key|signature|bearer)$",
    re.IGNORECASE,
)
"""Keys whose value is a secret: ``api_key``, ``x-api-key``, ``Authorization``, ``vertex_credentials``,
``private_key``, ``aws_secret_access_key``... but not counts such as ``max_tokens``."""
REDACTED = "***redacted***"
_URL_PASSWORD = re.compile(r"(?P<head>[A-Za-z][A-Za-z0-9+.-]*://[^/\s:@]*:)[^/\s@]+(?=@)")
_URL_SECRET_PARAM = re.compile(
    r"(?P<head>[?&](?:api_?key|key|token|access_token|sig|signature|password)=)[^&#\s]+", re.IGNORECASE
)


def _is_secret_key(key: Any) -> bool:
    return isinstance(key, str) and bool(SECRET.search(key.strip().replace("-", "_")))


def _redact_text(text: str) -> str:
    """``text`` with the password of any ``scheme://user:password@host`` and secret query values hidden."""
    if "://" in text or "=" in text:
        text = _URL_PASSWORD.sub(lambda m: m.group("head") + REDACTED, text)
        text = _URL_SECRET_PARAM.sub(lambda m: m.group("head") + REDACTED, text)
    return text


def redact(value: Any) -> Any:
    """A copy of ``value`` with every secret hidden, at any depth: the value of each secret-looking
    key (headers such as ``x-api-key`` and ``Authorization``, nested credentials such as
    ``vertex_credentials.private_key``), ``(name, value)`` header pairs, and ``user:password@``
    and key parameters in URLs."""
    if isinstance(value, dict):
        return {k: (REDACTED if _is_secret_key(k) and v else redact(v)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        if len(value) == 2 and _is_secret_key(value[0]) and value[1]:  # a header pair
            return [value[0], REDACTED]
        return [redact(v) for v in value]
    if isinstance(value, str):
        return _redact_text(value)
    return value


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return np.round(value, 5).tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def write_json(path: Path, value: Any, indent: int | None = 1) -> None:
    """Write ``value`` as JSON atomically (a reader never sees half a file); ``indent=None``: one line,
    by the C encoder (several times faster, for files rewritten often)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(_jsonable(value), indent=indent))
    os.replace(tmp, path)


def messages_for_log(messages: list[dict], image_names: list[str]) -> list[dict]:
    """``messages`` with each image data URL replaced, in order, by ``images/<name>.png``."""
    names = iter(image_names)
    out = []
    for msg in messages:
        content = msg["content"]
        if isinstance(content, list):
            content = [
                {"type": "image_url", "image_url": {"url": f"images/{next(names, 'unnamed')}.png"}}
                if block.get("type") == "image_url"
                else block
                for block in content
            ]
        out.append({**msg, "content": content})
    return out


def scene_facts(env: Any, obs: dict[str, Any], start_heights: dict[str, float]) -> dict[str, ObjectFacts]:
    """Per object: position, height, rise since reset, EE distance, lifted, contacts (simulator truth)."""
    base = env.unwrapped
    state = base.scene_state
    ee = np.asarray(obs["ee_pos"])
    facts = {}
    for name, pose in base.privileged_state()["objects"].items():  # the truth, whatever the perception
        body = state.body_id(name)
        facts[name] = ObjectFacts(
            pos=np.round(pose[:3], 4).tolist(),
            height=round(float(pose[2]), 4),
            rise=round(float(pose[2] - start_heights.get(name, pose[2])), 4),
            ee_distance=round(float(np.linalg.norm(pose[:3] - ee)), 4),
            lifted=bool(state.lifted(body)),
            contacts=sorted(base.model.body(b).name for b in state.contacts_of(body)),
        )
    return facts


class EpisodeLog:
    """The log folder of one episode."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.trace: list[dict[str, Any]] = []

    def replan_dir(self, n: int) -> Path:
        return self.root / f"replan_{n:03d}"

    def write_replan(
        self,
        n: int,
        request: dict[str, Any],
        messages: list[dict],
        images: dict[str, bytes],
        response: str | None,
        code: str | None,
        skills: dict[str, str],
        errors: list[str],
        usage: dict[str, Any] | None,
    ) -> Path:
        d = self.replan_dir(n)
        (d / "images").mkdir(parents=True, exist_ok=True)
        for name, png in images.items():
            (d / "images" / f"{name}.png").write_bytes(png)
        write_json(d / "request.json", {**redact(request), "messages": messages_for_log(messages, list(images))})
        if response is not None:
            (d / "response.txt").write_text(response)
        if code is not None:
            (d / "control.py").write_text(code)
        for name, src in skills.items():
            (d / "skills").mkdir(exist_ok=True)
            (d / "skills" / f"{name}.py").write_text(src)
        write_json(d / "errors.json", errors)
        write_json(d / "usage.json", usage or {})
        return d

    def write_actions(self, n: int, summary: str) -> None:
        """The compact action summary of block ``n`` (written when the block ends)."""
        (self.replan_dir(n) / "actions.txt").write_text(summary)

    def add_trace(self, record: BoundaryRecord) -> None:
        """Append one boundary (kept and written in its JSON form, :meth:`BoundaryRecord.to_dict`)."""
        self.trace.append(_jsonable(record.to_dict()))
        write_json(self.root / "trace.json", self.trace, indent=None)  # rewritten at every boundary

    def write_episode(self, result: dict[str, Any]) -> None:
        write_json(self.root / "episode.json", result)
