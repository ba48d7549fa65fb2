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

from agents.trace_spans import TraceSpan, attribute_value, messages_for_trace, model_of, provider_of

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

        attrs = {k: attribute_value(v) for k, v in attributes.items() if v is not None}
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
            name,
            context=self._context(parent),
            attributes={k: attribute_value(v) for k, v in attrs.items() if v is not None},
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
