"""OpenTelemetry traces of a sweep: sweep -> episode -> replan -> model call, over OTLP/HTTP.

    tracer = Tracer("http://localhost:6006/v1/traces")          # Phoenix; Tracer() is a no-op
    with tracer.sweep("vlcp57", model="vlcp/scripted", K=[50, 500]) as sweep:
        parent = tracer.traceparent()                          # hand it to worker processes
        ...                                                    # a worker: Tracer(endpoint, parent=parent)
        with tracer.episode(task, seed=0, K=50, model=m, family="ObjectPicks") as ep:
            with tracer.replan(0, step=0, K=50) as rp:          # one block: call, load, K steps
                with tracer.model_call(m, messages) as call:
                    reply = coder.complete(messages)
                    call.record(reply.usage, reply.text)        # or call.failed(err)
                rp.code(valid=True)
                rp.sandbox_error("step 37: ZeroDivisionError: ...", step=37)
                rp.success(info["success"])                     # the task's flag at the block's end
            ep.result(success=True, steps=213, replans=5, usage=result.usage)
    tracer.shutdown()

An episode that spans several calls (``reset``, then one ``step`` per block) starts its span
with ``ep = tracer.start_episode(...)``, passes ``parent=ep`` to each ``replan`` and calls
``ep.result(...)`` and ``ep.end()`` when it is over.

Model-call spans follow the OpenTelemetry GenAI semantic conventions (``gen_ai.operation.name``,
``gen_ai.provider.name``, ``gen_ai.request.model``, ``gen_ai.usage.input_tokens``,
``gen_ai.usage.output_tokens``, ``gen_ai.usage.cache_read.input_tokens``,
``gen_ai.usage.cache_creation.input_tokens``; with ``include_text``: ``gen_ai.input.messages``
and ``gen_ai.output.messages``); latency and cost, which the conventions do not name, are
``vlcp.latency_s`` (the call with its retries), ``vlcp.attempts`` and ``vlcp.cost_usd``.
Every span also carries the OpenInference attributes that Phoenix reads
(``openinference.span.kind``, ``llm.model_name``, ``llm.token_count.*``, ``llm.cost.total``,
``input.value``/``output.value`` with ``include_text``), so Phoenix shows tokens and cost.
Prompt and reply text are off by default (a prompt is tens of kilobytes); images are never
attached, only a placeholder naming their size.

A :class:`Tracer` owns its ``TracerProvider`` (nothing global is set). Without an endpoint it
is a no-op, and so it is, with a warning, when OpenTelemetry is not installed
(``pip install 'vlcp-gym[otel]'``; :func:`available` lets a CLI refuse up front). Spans
cross processes as a W3C ``traceparent`` string: :meth:`Tracer.traceparent` in the parent,
``episode(..., parent=...)`` in the worker; :func:`tracer_for` keeps one tracer per worker
process. Each episode's spans are flushed when the episode span ends.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import os
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

DEFAULT_ENDPOINT = "http://localhost:6006/v1/traces"
"""Phoenix's OTLP/HTTP traces endpoint (``phoenix serve``)."""
INSTALL_HINT = "pip install 'vlcp-gym[otel]' (opentelemetry-sdk and opentelemetry-exporter-otlp-proto-http)"
SERVICE_NAME = "vlcp-gym"
FLUSH_TIMEOUT_MS = 5000

log = logging.getLogger(__name__)


def available() -> bool:
    """True when the OpenTelemetry SDK and its OTLP/HTTP exporter can be imported."""
    try:
        import opentelemetry.exporter.otlp.proto.http.trace_exporter  # noqa: F401
        import opentelemetry.sdk.trace  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_endpoint(value: str | None) -> str:
    """``--otel`` without a value (or ``default``): ``OTEL_EXPORTER_OTLP_TRACES_ENDPOINT``, else Phoenix's."""
    if value and value != "default":
        return value
    return os.environ.get("OTEL_EXPORTER_OTLP_TRACES_ENDPOINT") or DEFAULT_ENDPOINT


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
                    self._span.set_attribute(key.replace("__", "."), _attr(value))
        return self

    def set_attributes(self, attributes: Mapping[str, Any]) -> TraceSpan:
        if self._span is not None:
            for key, value in attributes.items():
                if value is not None:
                    self._span.set_attribute(key, _attr(value))
        return self

    def event(self, name: str, attributes: Mapping[str, Any] | None = None) -> TraceSpan:
        if self._span is not None:
            self._span.add_event(name, {k: _attr(v) for k, v in (attributes or {}).items() if v is not None})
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


def _attr(value: Any) -> Any:
    """An OTel attribute value: str, bool, int, float or a homogeneous list of them."""
    if isinstance(value, (str, bool, int, float)):
        return value
    if hasattr(value, "item") and not isinstance(value, (list, tuple)):  # numpy scalars
        return value.item()
    if isinstance(value, (list, tuple)):
        items = [_attr(v) for v in value]
        scalar = items and isinstance(items[0], (str, bool, int, float))
        if scalar and all(type(v) is type(items[0]) for v in items):
            return items
        return json.dumps(items, default=str)
    if isinstance(value, Mapping):
        return json.dumps(value, default=str)
    return str(value)


_NOOP = TraceSpan()


class Tracer:
    """Exports spans over OTLP/HTTP to ``endpoint``; without one (or without OTel) a no-op.

    Args:
        endpoint: an OTLP/HTTP traces URL (``http://localhost:6006/v1/traces`` for Phoenix);
            ``None``: no tracing.
        include_text: attach prompt, reply and control code text (large: off by default).
        project: the Phoenix project (resource attribute ``openinference.project.name``).
        headers: extra HTTP headers for the exporter (an API key of a hosted collector).
        exporter: a ``SpanExporter`` to use instead of OTLP/HTTP (tests).
        parent: a W3C ``traceparent`` (from :meth:`traceparent` in another process) under which
            spans that have no parent of their own start: a bench worker's episodes go under the sweep.
    """

    def __init__(
        self,
        endpoint: str | None = None,
        include_text: bool = False,
        project: str = SERVICE_NAME,
        headers: Mapping[str, str] | None = None,
        exporter: Any = None,
        parent: str | None = None,
    ):
        self.endpoint, self.include_text, self.parent = endpoint, bool(include_text), parent
        self._provider = self._tracer = None
        if endpoint is None and exporter is None:
            return
        if not available():
            log.warning(
                "tracing to %s was asked for, but OpenTelemetry is not installed, so no spans are exported: %s",
                endpoint,
                INSTALL_HINT,
            )
            return
        from opentelemetry.sdk.resources import Resource
        from opentelemetry.sdk.trace import TracerProvider
        from opentelemetry.sdk.trace.export import BatchSpanProcessor

        if exporter is None:
            from opentelemetry.exporter.otlp.proto.http.trace_exporter import OTLPSpanExporter

            exporter = OTLPSpanExporter(endpoint=endpoint, headers=dict(headers or {}))
        resource = Resource.create({"service.name": SERVICE_NAME, "openinference.project.name": project})
        self._provider = TracerProvider(resource=resource)
        self._provider.add_span_processor(BatchSpanProcessor(exporter))
        self._tracer = self._provider.get_tracer("vlcp-gym.agents.tracing")

    @property
    def enabled(self) -> bool:
        return self._tracer is not None

    def _context(self, parent: str | TraceSpan | None):
        """The OTel context to start a span in: an explicit parent, else the current span, else ``self.parent``."""
        from opentelemetry import trace

        if isinstance(parent, TraceSpan):
            return trace.set_span_in_context(parent._span) if parent._span is not None else None
        if parent is None and trace.get_current_span().get_span_context().is_valid:
            return None  # the current span
        parent = parent or self.parent
        if not parent:
            return None
        from opentelemetry.trace.propagation.tracecontext import TraceContextTextMapPropagator

        return TraceContextTextMapPropagator().extract({"traceparent": parent})

    @contextlib.contextmanager
    def _span(
        self,
        name: str,
        attributes: Mapping[str, Any],
        parent: str | TraceSpan | None = None,
        kind: str = "INTERNAL",
        flush: bool = False,
    ) -> Iterator[TraceSpan]:
        if self._tracer is None:
            yield _NOOP
            return
        from opentelemetry.trace import SpanKind

        attrs = {k: _attr(v) for k, v in attributes.items() if v is not None}
        try:
            with self._tracer.start_as_current_span(
                name,
                context=self._context(parent),
                kind=getattr(SpanKind, kind),
                attributes=attrs,
                record_exception=True,
                set_status_on_exception=True,
            ) as span:
                yield TraceSpan(span, self.include_text)
        finally:
            if flush:
                self.flush()

    def sweep(self, name: str, **attributes: Any):
        """The root span of a sweep (``vlcp.sweep.*`` attributes: suite, model, K, episodes...)."""
        attrs = {f"vlcp.sweep.{k}": v for k, v in attributes.items()}
        described = ", ".join(f"{k}={v}" for k, v in attributes.items())
        return self._span(
            f"sweep {name}",
            {
                "openinference.span.kind": "CHAIN",
                "vlcp.sweep.name": name,
                "input.value": f"{name}: {described}" if described else name,
                **attrs,
            },
            flush=True,
        )

    @staticmethod
    def _episode_attrs(task, seed, K, model, family, alias, attributes) -> tuple[str, dict[str, Any]]:
        seed_text = "none" if seed is None else int(seed)
        attrs = {
            "openinference.span.kind": "AGENT",
            "vlcp.task": task,
            "vlcp.task_alias": alias,
            "vlcp.seed": None if seed is None else int(seed),
            "vlcp.K": int(K),
            "vlcp.model": model,
            "vlcp.family": family,
            "input.value": f"{task} seed {seed_text} K={K} model {model}",
            **{f"vlcp.{k}": v for k, v in attributes.items()},
        }
        return f"episode {alias or task} seed={seed_text} K={K}", attrs

    def episode(
        self,
        task: str,
        seed: int | None,
        K: int,
        model: str,
        family: str | None = None,
        parent: str | TraceSpan | None = None,
        alias: str | None = None,
        **attributes: Any,
    ):
        """One episode as a context manager; ``parent``: a ``traceparent`` from another process;
        ``alias``: the task's short name, for the span's name."""
        name, attrs = self._episode_attrs(task, seed, K, model, family, alias, attributes)
        return self._span(name, attrs, parent=parent, flush=True)

    def start_episode(
        self,
        task: str,
        seed: int | None,
        K: int,
        model: str,
        family: str | None = None,
        parent: str | TraceSpan | None = None,
        alias: str | None = None,
        **attributes: Any,
    ) -> TraceSpan:
        """One episode whose span outlives a ``with`` block (``reset`` ... ``step`` ... ``step``): call
        ``.end()`` on it; it is not made current, so pass it as ``parent=`` to :meth:`replan`."""
        if self._tracer is None:
            return _NOOP
        name, attrs = self._episode_attrs(task, seed, K, model, family, alias, attributes)
        span = self._tracer.start_span(
            name, context=self._context(parent), attributes={k: _attr(v) for k, v in attrs.items() if v is not None}
        )
        return TraceSpan(span, self.include_text, on_end=self.flush)

    def replan(
        self, index: int, step: int, K: int | None = None, parent: str | TraceSpan | None = None, **attributes: Any
    ):
        """One block: the request, the model call, the program load and the block's K steps."""
        attrs = {
            "openinference.span.kind": "CHAIN",
            "vlcp.replan.index": int(index),
            "vlcp.replan.step": int(step),
            "vlcp.K": K,
            **{f"vlcp.{k}": v for k, v in attributes.items()},
        }
        return self._span(f"replan {index} @ step {step}", attrs, parent=parent)

    def model_call(self, model: str, messages: Sequence[Mapping[str, Any]] | None = None, **request: Any):
        """One call to the coder (with its retries); ``request``: temperature, max_tokens..."""
        provider, name = provider_of(model), model_of(model)
        attrs: dict[str, Any] = {
            "openinference.span.kind": "LLM",
            "gen_ai.operation.name": "chat",
            "gen_ai.provider.name": provider,
            "gen_ai.request.model": name,
            "vlcp.model": model,
            "llm.model_name": name,
            "llm.system": provider,
            "llm.provider": provider,
            "gen_ai.request.temperature": request.get("temperature"),
            "gen_ai.request.max_tokens": request.get("max_tokens"),
            "gen_ai.request.top_p": request.get("top_p"),
        }
        if messages is not None and self.include_text:
            shaped = messages_for_trace(messages)
            text = json.dumps(shaped)
            attrs.update({"gen_ai.input.messages": text, "input.value": text, "input.mime_type": "application/json"})
            for i, msg in enumerate(shaped):
                attrs[f"llm.input_messages.{i}.message.role"] = msg["role"]
                attrs[f"llm.input_messages.{i}.message.content"] = "\n".join(
                    p.get("content") or p.get("uri", "") for p in msg["parts"]
                )
        return self._span(f"chat {model}", attrs, kind="CLIENT")

    def traceparent(self) -> str | None:
        """The W3C ``traceparent`` of the current span (pass it to ``episode(parent=...)`` elsewhere)."""
        if self._tracer is None:
            return None
        from opentelemetry.trace.propagation.tracecontext import TraceContextTextMapPropagator

        carrier: dict[str, str] = {}
        TraceContextTextMapPropagator().inject(carrier)
        return carrier.get("traceparent")

    def flush(self, timeout_ms: int = FLUSH_TIMEOUT_MS) -> bool:
        """Export what has ended; False if it did not finish in time (the collector is down, say)."""
        if self._provider is None:
            return True
        done = self._provider.force_flush(timeout_ms)
        if not done:
            log.warning("tracing: spans were not delivered to %s within %d ms", self.endpoint, timeout_ms)
        return done

    def shutdown(self) -> None:
        if self._provider is not None:
            self._provider.shutdown()
            self._provider = self._tracer = None

    def __enter__(self) -> Tracer:
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


NOOP_TRACER = Tracer()
"""A tracer that records nothing (the default of every hook)."""


@functools.lru_cache(maxsize=4)
def tracer_for(endpoint: str | None, include_text: bool = False, parent: str | None = None) -> Tracer:
    """One tracer per process, endpoint and parent (bench worker processes reuse it across episodes)."""
    return Tracer(endpoint, include_text, parent=parent) if endpoint else NOOP_TRACER


def probe(endpoint: str, timeout_s: float = 3.0) -> str | None:
    """POST an empty OTLP/HTTP export to ``endpoint``: None if it answers 2xx, else what went wrong."""
    import urllib.error
    import urllib.request

    request = urllib.request.Request(
        endpoint, data=b"", method="POST", headers={"Content-Type": "application/x-protobuf"}
    )
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            return None if 200 <= response.status < 300 else f"HTTP {response.status}"
    except urllib.error.HTTPError as err:
        return f"HTTP {err.code} {err.reason}"
    except (urllib.error.URLError, OSError) as err:
        return f"nothing answers at {endpoint} ({getattr(err, 'reason', err)})"
