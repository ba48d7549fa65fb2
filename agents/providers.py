"""Offline model providers registered with litellm: ``vlcp/<name>`` and ``file/<dir>``."""

from __future__ import annotations

from typing import Any

_REGISTERED: set[int] = set()


def register(litellm: Any) -> None:
    """Add the offline providers to ``litellm.custom_provider_map`` (once per process)."""
    if id(litellm) in _REGISTERED:
        return
    _REGISTERED.add(id(litellm))
