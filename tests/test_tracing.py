"""agents.tracing: the span tree and its attributes, delivered over OTLP/HTTP to an in-process receiver."""

from __future__ import annotations

import gzip
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from agents.llm import CallUsage, ModelCallError, UsageTotals
from agents.tracing import NOOP_TRACER, Tracer, probe

pytest.importorskip("opentelemetry.sdk", reason="the test extra installs the otel extra")
from opentelemetry.proto.collector.trace.v1.trace_service_pb2 import (  # noqa: E402
    ExportTraceServiceRequest,
    ExportTraceServiceResponse,
)

MODEL = "vlcp/scripted"
IMAGE = "data:image/png;base64," + "A" * 5000


class Receiver:
    """A tiny OTLP/HTTP collector: POST /v1/traces with a protobuf ExportTraceServiceRequest."""

    def __init__(self):
        self.requests: list[ExportTraceServiceRequest] = []
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                if self.path != "/v1/traces":
                    self.send_response(404)
                    self.end_headers()
                    return
                if self.headers.get("Content-Encoding") == "gzip":
                    body = gzip.decompress(body)
                request = ExportTraceServiceRequest()
                request.ParseFromString(body)
                receiver.requests.append(request)
                reply = ExportTraceServiceResponse().SerializeToString()
                self.send_response(200)
                self.send_header("Content-Type", "application/x-protobuf")
                self.send_header("Content-Length", str(len(reply)))
                self.end_headers()
                self.wfile.write(reply)

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.endpoint = f"http://127.0.0.1:{self.server.server_address[1]}/v1/traces"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def spans(self) -> list[dict]:
        """Every received span as a dict: name, ids, kind, status, attributes, events, resource."""
        out = []
        for request in self.requests:
            for rs in request.resource_spans:
                resource = {a.key: _value(a.value) for a in rs.resource.attributes}
                for ss in rs.scope_spans:
                    for s in ss.spans:
                        out.append(
                            {
                                "name": s.name,
                                "trace_id": s.trace_id.hex(),
                                "span_id": s.span_id.hex(),
                                "parent": s.parent_span_id.hex() or None,
                                "kind": s.kind,
                                "status": s.status.code,
                                "attributes": {a.key: _value(a.value) for a in s.attributes},
                                "events": [(e.name, {a.key: _value(a.value) for a in e.attributes}) for e in s.events],
                                "resource": resource,
                                "duration_ns": s.end_time_unix_nano - s.start_time_unix_nano,
                            }
                        )
        return out

    def close(self):
        self.server.shutdown()
        self.server.server_close()


def _value(v):
    kind = v.WhichOneof("value")
    if kind == "array_value":
        return [_value(x) for x in v.array_value.values]
    return getattr(v, kind)


@pytest.fixture
def receiver():
    r = Receiver()
    yield r
    r.close()


def _messages():
    return [
        {"role": "system", "content": [{"type": "text", "text": "Block A: the robot"}]},
        {
            "role": "user",
            "content": [
                {"type": "text", "text": "step 0: write control(obs, J)"},
                {"type": "image_url", "image_url": {"url": IMAGE}},
            ],
        },
    ]


def _episode(tracer: Tracer, parent: str | None):
    """What the wrapper does in one two-block episode: a good program, then a failed call."""
    with tracer.episode(
        "pick_up_the_alphabet_soup_and_place_it_in_the_basket",
        seed=3,
        K=50,
        model=MODEL,
        family="ObjectPicks",
        parent=parent,
        alias="alphabet_soup",
        options="error_rate=0.3",
    ) as ep:
        with tracer.replan(0, step=0, K=50) as rp:
            with tracer.model_call(MODEL, _messages(), temperature=0.0, max_tokens=4096) as call:
                call.record(
                    CallUsage(
                        prompt_tokens=12000,
                        cached_tokens=9000,
                        cache_creation_tokens=100,
                        output_tokens=300,
                        latency_s=1.25,
                        cost_usd=0.0123,
                        attempts=2,
                    ),
                    "# control\ndef control(obs, J): ...",
                    response_model="scripted-1",
                )
            rp.code(valid=True, code="def control(obs, J): ...", skills=1)
            rp.sandbox_error("step 37: ZeroDivisionError: division by zero\n-> the arm held", step=37)
            rp.success(False, fallback_steps=13)
        with tracer.replan(1, step=50, K=50) as rp:
            with tracer.model_call(MODEL, _messages()) as call:
                call.failed(ModelCallError("the call failed after 5 attempt(s): timeout", attempts=5, latency_s=9.0))
            rp.code(valid=False, status="model call failed")
            rp.success(True)
        usage = UsageTotals()
        usage.add(
            CallUsage(prompt_tokens=12000, cached_tokens=9000, output_tokens=300, latency_s=1.25, cost_usd=0.0123)
        )
        ep.result(success=True, steps=87, replans=2, usage=usage)


def test_span_tree_and_attributes_arrive_over_otlp_http(receiver):
    parent_tracer = Tracer(receiver.endpoint)
    with parent_tracer.sweep("ObjectPicks", model=MODEL, K=[10, 50, 500], episodes=1) as sweep:
        assert sweep.recording
        traceparent = parent_tracer.traceparent()
        assert traceparent and traceparent.startswith("00-")
        # a worker: its own tracer, in a thread that does not inherit the sweep's context
        worker = threading.Thread(target=lambda: _episode(Tracer(receiver.endpoint), traceparent))
        worker.start()
        worker.join()
    parent_tracer.shutdown()

    spans = receiver.spans()
    by_name = {s["name"].split(" ")[0]: [] for s in spans}
    for s in spans:
        by_name[s["name"].split(" ")[0]].append(s)
    assert sorted((k, len(v)) for k, v in by_name.items()) == [("chat", 2), ("episode", 1), ("replan", 2), ("sweep", 1)]
    assert len({s["trace_id"] for s in spans}) == 1, "one trace across processes"
    (sweep,), (episode,) = by_name["sweep"], by_name["episode"]
    assert sweep["parent"] is None and episode["parent"] == sweep["span_id"]
    assert all(r["parent"] == episode["span_id"] for r in by_name["replan"])
    replans = sorted(by_name["replan"], key=lambda s: s["attributes"]["vlcp.replan.index"])
    calls = {c["parent"]: c for c in by_name["chat"]}
    assert set(calls) == {r["span_id"] for r in replans}

    assert sweep["attributes"]["vlcp.sweep.K"] == [10, 50, 500]
    assert sweep["resource"]["service.name"] == "vlcp-gym"
    assert episode["name"] == "episode alphabet_soup seed=3 K=50"
    ea = episode["attributes"]
    assert (ea["vlcp.task"], ea["vlcp.seed"], ea["vlcp.K"], ea["vlcp.family"]) == (
        "pick_up_the_alphabet_soup_and_place_it_in_the_basket",
        3,
        50,
        "ObjectPicks",
    )
    assert ea["vlcp.success"] is True and ea["vlcp.steps"] == 87 and ea["vlcp.replans"] == 2
    assert ea["vlcp.options"] == "error_rate=0.3" and ea["openinference.span.kind"] == "AGENT"

    ok_call, bad_call = calls[replans[0]["span_id"]], calls[replans[1]["span_id"]]
    a = ok_call["attributes"]
    assert ok_call["name"] == f"chat {MODEL}" and ok_call["kind"] == 3  # SPAN_KIND_CLIENT
    assert a["gen_ai.operation.name"] == "chat" and a["gen_ai.provider.name"] == "vlcp"
    assert a["gen_ai.request.model"] == "scripted" and a["vlcp.model"] == MODEL  # the model, not litellm's route
    assert a["gen_ai.response.model"] == "scripted-1"
    assert (a["gen_ai.usage.input_tokens"], a["gen_ai.usage.output_tokens"]) == (12000, 300)
    assert a["gen_ai.usage.cache_read.input_tokens"] == 9000
    assert a["gen_ai.usage.cache_creation.input_tokens"] == 100
    assert a["vlcp.latency_s"] == 1.25 and a["vlcp.cost_usd"] == 0.0123 and a["vlcp.attempts"] == 2
    assert a["gen_ai.request.temperature"] == 0.0 and a["gen_ai.request.max_tokens"] == 4096
    assert a["llm.token_count.prompt"] == 12000 and a["llm.token_count.total"] == 12300
    assert a["llm.cost.total"] == 0.0123
    assert not any(k in a for k in ("gen_ai.input.messages", "gen_ai.output.messages", "input.value")), (
        "no prompt or reply text unless asked"
    )
    assert bad_call["status"] == 2 and bad_call["attributes"]["error.type"] == "ModelCallError"  # STATUS_CODE_ERROR
    assert bad_call["attributes"]["vlcp.attempts"] == 5

    first, second = replans[0]["attributes"], replans[1]["attributes"]
    assert first["vlcp.code.valid"] is True and first["vlcp.success"] is False and first["vlcp.fallback_steps"] == 13
    assert "vlcp.code" not in first
    (event,) = replans[0]["events"]
    assert event[0] == "vlcp.error" and event[1]["vlcp.step"] == 37 and "ZeroDivisionError" in event[1]["message"]
    assert second["vlcp.code.valid"] is False and second["vlcp.code.status"] == "model call failed"
    assert second["vlcp.success"] is True and replans[1]["status"] == 2


def test_wrapper_style_episode_spans_reset_and_steps_and_goes_under_the_sweep(receiver):
    """ReplanWrapper's shape: the episode span starts in reset() and ends in the last step()."""
    sweeper = Tracer(receiver.endpoint)
    with sweeper.sweep("alphabet_soup"):
        worker = Tracer(receiver.endpoint, parent=sweeper.traceparent())
    sweeper.shutdown()

    def in_a_thread(fn):
        t = threading.Thread(target=fn)
        t.start()
        t.join()

    state = {}
    in_a_thread(lambda: state.update(ep=worker.start_episode("alphabet_soup", 0, 250, MODEL, "ObjectPicks")))
    for n in range(2):  # each step() call: one block, from its own thread even

        def block(n=n):
            with worker.replan(n, step=250 * n, K=250, parent=state["ep"]) as rp:
                with worker.model_call(MODEL) as call:
                    call.record({"prompt_tokens": 10, "output_tokens": 2})
                rp.code(valid=True)
                rp.success(n == 1)

        in_a_thread(block)
    state["ep"].result(success=True, steps=300, replans=2)
    state["ep"].end()
    worker.shutdown()
    spans = {s["name"].split(" ")[0] + str(s["attributes"].get("vlcp.replan.index", "")): s for s in receiver.spans()}
    assert spans["episode"]["parent"] == spans["sweep"]["span_id"]
    assert spans["replan0"]["parent"] == spans["replan1"]["parent"] == spans["episode"]["span_id"]
    chats = [s for s in receiver.spans() if s["name"].startswith("chat")]
    assert {c["parent"] for c in chats} == {spans["replan0"]["span_id"], spans["replan1"]["span_id"]}
    assert spans["episode"]["attributes"]["vlcp.success"] is True


def test_prompt_and_reply_text_only_with_the_flag(receiver):
    tracer = Tracer(receiver.endpoint, include_text=True)
    _episode(tracer, None)
    tracer.shutdown()
    ok_call = next(s for s in receiver.spans() if s["name"].startswith("chat") and s["status"] != 2)
    a = ok_call["attributes"]
    shaped = json.loads(a["gen_ai.input.messages"])
    assert [m["role"] for m in shaped] == ["system", "user"]
    assert shaped[1]["parts"][0] == {"type": "text", "content": "step 0: write control(obs, J)"}
    assert shaped[1]["parts"][1]["modality"] == "image" and "base64" not in a["gen_ai.input.messages"]
    assert json.loads(a["gen_ai.output.messages"])[0]["parts"][0]["content"].startswith("# control")
    assert a["output.value"].startswith("# control")
    replan = next(s for s in receiver.spans() if s["name"].startswith("replan 0"))
    assert replan["attributes"]["vlcp.code"] == "def control(obs, J): ..."


def test_without_an_endpoint_nothing_is_recorded_and_the_hooks_still_work():
    assert not NOOP_TRACER.enabled and NOOP_TRACER.traceparent() is None
    with NOOP_TRACER.sweep("x") as sweep:
        assert not sweep.recording
        _episode(NOOP_TRACER, NOOP_TRACER.traceparent())
    assert NOOP_TRACER.flush()


def test_probe_says_whether_a_collector_answers(receiver):
    assert probe(receiver.endpoint) is None
    receiver_port = int(receiver.endpoint.split(":")[2].split("/")[0])
    receiver.close()
    assert "nothing answers" in probe(f"http://127.0.0.1:{receiver_port}/v1/traces", timeout_s=1)


def test_an_otel_sweep_delivers_the_span_tree_to_the_receiver(receiver, tmp_path):
    """End to end: ``vlcp-bench run --otel`` (worker processes, the wrapper's hooks) to the receiver."""
    import subprocess
    import sys

    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "vlcp_bench.cli",
            "run",
            "--suite",
            "alphabet_soup",
            "--model",
            "vlcp/scripted",
            "--K",
            "250",
            "--episodes",
            "2",
            "--workers",
            "2",
            "--out",
            str(out),
            "--otel",
            receiver.endpoint,
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    spans = receiver.spans()
    (sweep,) = [s for s in spans if s["name"].startswith("sweep")]
    episodes = [s for s in spans if s["name"].startswith("episode")]
    replans = [s for s in spans if s["name"].startswith("replan")]
    calls = [s for s in spans if s["name"].startswith("chat")]
    assert len(episodes) == 2 and all(e["parent"] == sweep["span_id"] for e in episodes)
    assert {r["parent"] for r in replans} == {e["span_id"] for e in episodes}
    assert len(calls) == len(replans) >= 2 and {c["parent"] for c in calls} <= {r["span_id"] for r in replans}
    assert all(c["attributes"]["gen_ai.usage.input_tokens"] > 0 for c in calls)


def test_the_wrapper_writes_an_episode_video(module_soup_env, tmp_path):
    from pathlib import Path

    from agents import ReplanWrapper

    with ReplanWrapper(module_soup_env, "vlcp/scripted", K=50, video=True, log_dir=tmp_path) as agent:
        result = agent.run_episode(seed=0, max_steps=60)
    video = Path(result.log_dir) / "episode.mp4"
    assert video.exists() and video.stat().st_size > 1000
