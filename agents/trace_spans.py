"""The span side of :mod:`agents.tracing`: :class:`TraceSpan` (attributes, events, GenAI usage)
and the helpers that turn model strings, usage objects and chat messages into OTel attributes."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any


def model_of(model: str) -> str:
    """The model's own name, without litellm's provider prefix: ``anthropic/claude-x`` -> ``claude-x``."""
    return model.split("/", 1)[1] if "/" in model else model


def provider_of(model: str) -> str:
    """``gen_ai.provider.name`` from a litellm model string: ``anthropic/claude-...`` -> ``anthropic``."""
    head, sep, _ = model.partition("/")
    if sep:
        return head
    lowered = model.lower()
    for prefix, name in (
        ("claude", "anthropic"),
        ("gpt", "openai"),
        ("o1", "openai"),
        ("o3", "openai"),
        ("gemini", "gcp.gemini"),
        ("mistral", "mistral_ai"),
    ):
        if lowered.startswith(prefix):
            return name
    return "unknown"


def _usage_dict(usage: Any) -> dict[str, Any]:
    if usage is None:
        return {}
    if isinstance(usage, Mapping):
        return dict(usage)
    if hasattr(usage, "to_dict"):
        return usage.to_dict()
    return dict(vars(usage))


def messages_for_trace(messages: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """OpenAI-style chat messages in the GenAI conventions' shape (role, parts); images as placeholders."""
    out = []
    for msg in messages:
        content = msg.get("content")
        blocks: list[Mapping[str, Any]] = (
            content if isinstance(content, list) else [{"type": "text", "text": content or ""}]
        )
        parts = []
        for block in blocks:
            if block.get("type") == "image_url":
                url = (block.get("image_url") or {}).get("url", "")
                parts.append(
                    {
                        "type": "uri",
                        "modality": "image",
                        "uri": url if not url.startswith("data:") else f"(image omitted, {len(url)} chars)",
                    }
                )
            else:
                parts.append({"type": "text", "content": block.get("text", "")})
        out.append({"role": msg.get("role", "user"), "parts": parts})
    return out


class TraceSpan:
    """A span with the few verbs the agent needs; the no-op tracer hands out ones that do nothing."""

    def __init__(self, span: Any = None, include_text: bool = False, on_end: Any = None):
        self._span = span
        self.include_text = include_text
        self._on_end = on_end

    @property
    def recording(self) -> bool:
        return self._span is not None

    def end(self) -> None:
        """End a span started with ``start_episode`` (context-managed spans end themselves)."""
        if self._span is not None:
            span, self._span = self._span, None
            span.end()
            if self._on_end is not None:
                self._on_end()

    def set(self, **attributes: Any) -> TraceSpan:
        """Set attributes (``None`` values are skipped; dots may be written as ``__``)."""
        if self._span is not None:
            for key, value in attributes.items():
                if value is not None:
                    self._span.set_attribute(key.replace("__", "."), attribute_value(value))
        return self

    def set_attributes(self, attributes: Mapping[str, Any]) -> TraceSpan:
        if self._span is not None:
            for key, value in attributes.items():
                if value is not None:
                    self._span.set_attribute(key, attribute_value(value))
        return self

    def event(self, name: str, attributes: Mapping[str, Any] | None = None) -> TraceSpan:
        if self._span is not None:
            self._span.add_event(name, {k: attribute_value(v) for k, v in (attributes or {}).items() if v is not None})
        return self

    def output(self, text: str) -> TraceSpan:
        """What the span came to, as a viewer's "output" column shows it (a sweep's summary line, say)."""
        return self.set_attributes({"output.value": text})

    def fail(self, description: str, error_type: str | None = None) -> TraceSpan:
        """Mark the span as an error (red in a trace viewer)."""
        if self._span is not None:
            from opentelemetry.trace import Status, StatusCode

            self._span.set_status(Status(StatusCode.ERROR, description[:500]))
            if error_type:
                self._span.set_attribute("error.type", error_type)
        return self

    # -- episode
    def result(self, success: bool, steps: int, replans: int, usage: Any = None, **extra: Any) -> TraceSpan:
        """The episode's outcome and its summed usage (``UsageTotals`` or a dict)."""
        u = _usage_dict(usage)
        self.set_attributes(
            {
                "vlcp.success": bool(success),
                "vlcp.steps": int(steps),
                "vlcp.replans": int(replans),
                "vlcp.usage.calls": u.get("calls"),
                "vlcp.usage.failed_calls": u.get("failed_calls"),
                "vlcp.usage.input_tokens": u.get("prompt_tokens"),
                "vlcp.usage.output_tokens": u.get("output_tokens"),
                "vlcp.usage.cached_tokens": u.get("cached_tokens"),
                "vlcp.cost_usd": u.get("cost_usd"),
                "vlcp.latency_s": u.get("latency_s"),
                "llm.token_count.prompt": u.get("prompt_tokens"),
                "llm.token_count.completion": u.get("output_tokens"),
                "output.value": f"{'success' if success else 'failure'} after {steps} steps, {replans} replans",
            }
        )
        return self.set_attributes({f"vlcp.{k}": v for k, v in extra.items()})

    # -- replan
    def code(
        self, valid: bool, status: str | None = None, code: str | None = None, skills: int | None = None
    ) -> TraceSpan:
        """Whether the reply's program was accepted and loaded; ``status`` says why not."""
        self.set_attributes(
            {
                "vlcp.code.valid": bool(valid),
                "vlcp.code.status": status or ("ok" if valid else None),
                "vlcp.skills_written": skills,
            }
        )
        if code is not None and self.include_text:
            self.set_attributes({"vlcp.code": code})
        if not valid:
            self.fail(f"code rejected: {status}" if status else "code rejected", "invalid_code")
        return self

    def sandbox_error(self, message: str, step: int | None = None, kind: str = "sandbox") -> TraceSpan:
        """An error of the block as an event (``vlcp.error``): the program failed, a skill did not import..."""
        return self.event("vlcp.error", {"vlcp.error.kind": kind, "vlcp.step": step, "message": message[:4000]})

    def success(self, success: bool, **extra: Any) -> TraceSpan:
        """The task's success flag at the end of the block (and any block facts: ``fallback_steps``...)."""
        self.set_attributes({"vlcp.success": bool(success), **{f"vlcp.{k}": v for k, v in extra.items()}})
        return self

    # -- model call
    def record(self, usage: Any, reply_text: str | None = None, response_model: str | None = None) -> TraceSpan:
        """The call's usage (``CallUsage`` or its dict) and, with ``include_text``, the reply."""
        u = _usage_dict(usage)
        prompt, output = u.get("prompt_tokens"), u.get("output_tokens")
        self.set_attributes(
            {
                "gen_ai.response.model": response_model,
                "gen_ai.usage.input_tokens": prompt,
                "gen_ai.usage.output_tokens": output,
                "gen_ai.usage.cache_read.input_tokens": u.get("cached_tokens"),
                "gen_ai.usage.cache_creation.input_tokens": u.get("cache_creation_tokens"),
                "vlcp.latency_s": u.get("latency_s"),
                "vlcp.attempts": u.get("attempts"),
                "vlcp.cost_usd": u.get("cost_usd"),
                "llm.token_count.prompt": prompt,
                "llm.token_count.completion": output,
                "llm.token_count.total": None if prompt is None and output is None else (prompt or 0) + (output or 0),
                "llm.token_count.prompt_details.cache_read": u.get("cached_tokens"),
                "llm.token_count.prompt_details.cache_write": u.get("cache_creation_tokens"),
                "llm.cost.total": u.get("cost_usd"),
            }
        )
        if reply_text is not None and self.include_text:
            self.set_attributes(
                {
                    "gen_ai.output.messages": json.dumps(
                        [
                            {
                                "role": "assistant",
                                "finish_reason": "stop",
                                "parts": [{"type": "text", "content": reply_text}],
                            }
                        ]
                    ),
                    "output.value": reply_text,
                    "output.mime_type": "text/plain",
                    "llm.output_messages.0.message.role": "assistant",
                    "llm.output_messages.0.message.content": reply_text,
                }
            )
        return self

    def failed(
        self, error: BaseException | str, attempts: int | None = None, latency_s: float | None = None
    ) -> TraceSpan:
        """The call failed after every retry (``ModelCallError``)."""
        attempts = attempts if attempts is not None else getattr(error, "attempts", None)
        latency_s = latency_s if latency_s is not None else getattr(error, "latency_s", None)
        self.set_attributes({"vlcp.attempts": attempts, "vlcp.latency_s": latency_s})
        kind = type(error).__name__ if isinstance(error, BaseException) else "ModelCallError"
        return self.fail(str(error), kind)


def attribute_value(value: Any) -> Any:
    """An OTel attribute value: str, bool, int, float or a homogeneous list of them."""
    if isinstance(value, (str, bool, int, float)):
        return value
    if hasattr(value, "item") and not isinstance(value, (list, tuple)):  # numpy scalars
        return value.item()
    if isinstance(value, (list, tuple)):
        items = [attribute_value(v) for v in value]
        scalar = items and isinstance(items[0], (str, bool, int, float))
        if scalar and all(type(v) is type(items[0]) for v in items):
            return items
        return json.dumps(items, default=str)
    if isinstance(value, Mapping):
        return json.dumps(value, default=str)
    return str(value)
