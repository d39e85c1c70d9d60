"""The LLM client against a real chat-completions HTTP server on 127.0.0.1 (no internet).

The server is ``http.server.ThreadingHTTPServer`` serving ``/v1/chat/completions``; each test scripts
its answers with a function of the request body. Backoff sleeps are injected (recorded, not slept).
"""

from __future__ import annotations

import json
import random
import re
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cogrnav.categories import natural_name
from cogrnav.commonsense.cache import QueryCache
from cogrnav.commonsense.llm import LLMConfig, LLMQueryError, build_llm_prior, sanitize_url
from cogrnav.commonsense.prior import load_prior, save_prior

TARGETS = ["RemoteControl", "Pan"]
CATS = ["Television", "Toaster", "StoveBurner", "RemoteControl"]
KEY_ENV = "COGRNAV_TEST_LLM_KEY"
SECRET = "sk-test-SECRET-4f9a7c1e"


# --- the server -----------------------------------------------------------------------------


@dataclass
class Reply:
    """One scripted HTTP reply."""

    content: str | None = None
    status: int = 200
    finish_reason: str = "stop"
    refusal: str | None = None
    delay: float = 0.0
    headers: dict[str, str] = field(default_factory=dict)
    body: Any = None  # raw JSON body for error statuses


Script = Callable[[dict[str, Any], int], Reply]


class FakeLLM:
    """A chat-completions server; ``script(request_json, n_th_request) -> Reply``."""

    def __init__(self) -> None:
        self.requests: list[dict[str, Any]] = []
        self.auth: list[str | None] = []
        self.script: Script = lambda req, i: Reply(content=good_answer(req))
        self.lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:  # keep test output clean
                pass

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with outer.lock:
                    outer.requests.append(body)
                    outer.auth.append(self.headers.get("Authorization"))
                    i = len(outer.requests) - 1
                if self.path != "/v1/chat/completions":
                    self.send_response(404)
                    self.end_headers()
                    return
                r = outer.script(body, i)
                if r.delay:
                    time.sleep(r.delay)
                if r.status != 200:
                    payload = json.dumps(r.body or {"error": {"message": f"status {r.status}"}})
                else:
                    msg: dict[str, Any] = {"role": "assistant", "content": r.content}
                    if r.refusal is not None:
                        msg["refusal"] = r.refusal
                    payload = json.dumps(
                        {
                            "id": f"chatcmpl-{i}",
                            "object": "chat.completion",
                            "created": 0,
                            "model": "fake-model-2024",
                            "choices": [
                                {"index": 0, "message": msg, "finish_reason": r.finish_reason}
                            ],
                            "usage": {
                                "prompt_tokens": 1,
                                "completion_tokens": 1,
                                "total_tokens": 2,
                            },
                        }
                    )
                data = payload.encode()
                try:
                    self.send_response(r.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for k, v in r.headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # client timed out and left
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server() -> Iterator[FakeLLM]:
    s = FakeLLM()
    yield s
    s.close()


# --- helpers --------------------------------------------------------------------------------


def prompt_of(req: dict[str, Any]) -> str:
    return str(req["messages"][0]["content"])


def target_of(req: dict[str, Any]) -> str:
    m = re.search(r'If you are finding a "([^"]+)"', prompt_of(req))
    assert m, "prompt has no Fig. 3 question"
    return m.group(1)


def is_negative(req: dict[str, Any]) -> bool:
    return "unlikely locating the target object near these" in prompt_of(req)


def value(target: str, cat: str, negative: bool) -> float:
    """Deterministic scripted likelihood, distinct per (target, category, polarity)."""
    h = (sum(map(ord, target)) * 7 + sum(map(ord, cat)) * 3 + (11 if negative else 0)) % 101
    return round(h / 100.0, 2)


def good_values(req: dict[str, Any]) -> dict[str, float]:
    t, neg = target_of(req), is_negative(req)
    return {natural_name(c): value(t, natural_name(c), neg) for c in CATS}


def good_answer(req: dict[str, Any]) -> str:
    return json.dumps(good_values(req))


def expected_matrix() -> np.ndarray:
    return np.array(
        [
            [
                value(natural_name(t), natural_name(c), False)
                - value(natural_name(t), natural_name(c), True)
                for c in CATS
            ]
            for t in TARGETS
        ],
        np.float32,
    )


def cfg(server: FakeLLM, **kw: Any) -> LLMConfig:
    base: dict[str, Any] = dict(
        base_url=server.url,
        model="fake-model",
        api_key_env=KEY_ENV,
        max_retries=2,
        timeout=5.0,
        backoff_base=0.01,
    )
    base.update(kw)
    return LLMConfig(**base)


def build(server: FakeLLM, tmp_path: Path, sleeps: list[float] | None = None, **kw: Any):
    sl = sleeps if sleeps is not None else []
    return build_llm_prior(
        cfg(server, **kw),
        TARGETS,
        CATS,
        str(tmp_path / "cache.jsonl"),
        progress=False,
        sleep=sl.append,
        rng=random.Random(0),
    )


def first_bad_then_good(bad: Reply) -> Script:
    """The first request of every (target, polarity) gets ``bad``, the next a good answer."""
    seen: set[tuple[str, bool]] = set()

    def script(req: dict[str, Any], i: int) -> Reply:
        k = (target_of(req), is_negative(req))
        if k not in seen:
            seen.add(k)
            return bad
        return Reply(content=good_answer(req))

    return script


N_QUERIES = len(TARGETS) * 2


# --- good answers ---------------------------------------------------------------------------


def test_good_json_gives_eq1_matrix_and_sends_schema(server: FakeLLM, tmp_path: Path) -> None:
    prior = build(server, tmp_path)
    np.testing.assert_allclose(prior.matrix, expected_matrix(), atol=1e-6)
    assert len(server.requests) == N_QUERIES
    rf = server.requests[0]["response_format"]
    assert rf["type"] == "json_schema"
    schema = rf["json_schema"]["schema"]
    assert sorted(schema["required"]) == sorted(natural_name(c) for c in CATS)
    assert schema["additionalProperties"] is False
    assert server.requests[0]["model"] == "fake-model"
    assert server.requests[0]["temperature"] == 0.0
    pv = prior.provenance
    assert pv["source"] == "llm" and pv["stand_in"] is False
    assert pv["model"] == "fake-model" and pv["served_models"] == ["fake-model-2024"]
    assert pv["endpoint_host"] == "127.0.0.1" and pv["structured_output"] == [True]
    assert len(pv["prompt_hash"]) == 16 and pv["sampling"]["samples"] == 1
    # The cache holds every raw response and the parsed likelihoods.
    recs = [json.loads(line) for line in (tmp_path / "cache.jsonl").read_text().splitlines()]
    assert len(recs) == N_QUERIES and all(r["status"] == "ok" for r in recs)
    assert recs[0]["raw"]["choices"][0]["message"]["content"] == json.dumps(
        good_values(server.requests[0])
    )
    assert set(recs[0]["likelihoods"]) == set(CATS)
    assert {"model", "endpoint_host", "date", "prompt_hash", "temperature"} <= set(recs[0])


def test_plain_text_with_json_inside(server: FakeLLM, tmp_path: Path) -> None:
    server.script = lambda req, i: Reply(
        content="Let me think about the room.\n```json\n" + good_answer(req) + "\n```\nDone."
    )
    prior = build(server, tmp_path)
    np.testing.assert_allclose(prior.matrix, expected_matrix(), atol=1e-6)
    assert len(server.requests) == N_QUERIES


def test_samples_are_averaged(server: FakeLLM, tmp_path: Path) -> None:
    # Sample 1 (seed 101) answers 1 - v where sample 0 answers v; the mean must be used.
    def script(req: dict[str, Any], i: int) -> Reply:
        vals = good_values(req)
        if req.get("seed") == 101:
            vals = {k: round(1.0 - v, 2) for k, v in vals.items()}
        return Reply(content=json.dumps(vals))

    server.script = script
    prior = build(server, tmp_path, samples=2, seed=100, temperature=0.7)
    assert len(server.requests) == 2 * N_QUERIES
    assert {r["seed"] for r in server.requests} == {100, 101}
    assert all(r["temperature"] == 0.7 for r in server.requests)
    # mean(v, 1 - v) = 0.5 for both polarities -> M = 0 everywhere.
    np.testing.assert_allclose(prior.matrix, 0.0, atol=1e-6)
    assert prior.provenance["sampling"] == {
        "temperature": 0.7,
        "samples": 2,
        "max_tokens": 1024,
        "seed": 100,
    }


# --- bad answers are retried, then reported ---------------------------------------------------

BAD_CASES: dict[str, tuple[Reply, str]] = {
    "not_json": (Reply(content="The television, definitely."), "no JSON object"),
    "missing": (
        Reply(content=json.dumps({"television": 0.9, "toaster": 0.1})),
        "missing categories",
    ),
    "extra": (
        Reply(
            content=json.dumps(
                {
                    "television": 0.9,
                    "toaster": 0.1,
                    "stove burner": 0.2,
                    "remote control": 1.0,
                    "sofa": 0.8,
                }
            )  # fmt: skip
        ),
        "extra categories ['sofa']",
    ),
    "out_of_range": (
        Reply(
            content=json.dumps(
                {"television": 1.7, "toaster": 0.1, "stove burner": 0.2, "remote control": 1.0}
            )
        ),
        "outside [0, 1]",
    ),
    "non_numeric": (
        Reply(
            content=json.dumps(
                {"television": "high", "toaster": None, "stove burner": 0.2, "remote control": 1}
            )
        ),
        "not a number",
    ),
    "refusal_field": (Reply(content=None, refusal="I can't help with that."), "refusal"),
    "refusal_text": (Reply(content="I'm sorry, but I cannot provide that."), "refusal"),
    "truncated": (Reply(content='{"television": 0.9, "toa', finish_reason="length"), "truncated"),
    "http_500": (Reply(status=500), "HTTP 500"),
    "http_503": (Reply(status=503), "HTTP 503"),
    "http_429": (Reply(status=429), "HTTP 429"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_answer_is_retried_then_succeeds(server: FakeLLM, tmp_path: Path, case: str) -> None:
    bad, _ = BAD_CASES[case]
    server.script = first_bad_then_good(bad)
    sleeps: list[float] = []
    prior = build(server, tmp_path, sleeps)
    np.testing.assert_allclose(prior.matrix, expected_matrix(), atol=1e-6)
    assert len(server.requests) == 2 * N_QUERIES  # one bad + one good per query
    assert len(sleeps) == N_QUERIES  # one backoff per query
    # The failed attempt is kept in the cache with its raw answer.
    rec = json.loads((tmp_path / "cache.jsonl").read_text().splitlines()[0])
    assert rec["attempts"] == 2 and len(rec["failed_attempts"]) == 1


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_answer_forever_is_a_clear_error(server: FakeLLM, tmp_path: Path, case: str) -> None:
    bad, problem = BAD_CASES[case]
    server.script = lambda req, i: bad
    sleeps: list[float] = []
    with pytest.raises(LLMQueryError) as ei:
        build(server, tmp_path, sleeps, max_retries=2)
    msg = str(ei.value)
    assert "'remote control' (RemoteControl)" in msg and "positive prompt" in msg
    assert "gave up after 3 attempts" in msg and problem in msg, msg
    assert len(server.requests) == 3 and len(sleeps) == 2
    # Nothing was silently filled in: no prior, one failed record, no ok record.
    cache = QueryCache(tmp_path / "cache.jsonl")
    assert cache.ok == {} and cache.n_failed == 1


def test_backoff_is_exponential_with_jitter_and_honours_retry_after(
    server: FakeLLM, tmp_path: Path
) -> None:
    server.script = lambda req, i: Reply(status=429, headers={"Retry-After": "0.5"})
    sleeps: list[float] = []
    with pytest.raises(LLMQueryError):
        build(server, tmp_path, sleeps, max_retries=3, backoff_base=0.1, backoff_max=10.0)
    assert len(sleeps) == 3
    assert all(s >= 0.5 for s in sleeps)  # Retry-After respected
    server.script = lambda req, i: Reply(status=500)
    sleeps.clear()
    (tmp_path / "cache.jsonl").unlink()
    with pytest.raises(LLMQueryError):
        build(server, tmp_path, sleeps, max_retries=4, backoff_base=0.1, backoff_max=0.5)
    # base * 2^k with jitter in [0.5, 1] of it, capped at backoff_max.
    for k, s in enumerate(sleeps):
        cap = min(0.5, 0.1 * 2**k)
        assert cap * 0.5 <= s <= cap, (k, s)
    assert len(set(sleeps)) == len(sleeps)


def test_429_then_ok(server: FakeLLM, tmp_path: Path) -> None:
    server.script = lambda req, i: Reply(status=429) if i == 0 else Reply(content=good_answer(req))
    prior = build(server, tmp_path)
    np.testing.assert_allclose(prior.matrix, expected_matrix(), atol=1e-6)
    assert len(server.requests) == N_QUERIES + 1


def test_timeout_is_retried(server: FakeLLM, tmp_path: Path) -> None:
    server.script = lambda req, i: (
        Reply(content=good_answer(req), delay=1.5) if i == 0 else Reply(content=good_answer(req))
    )
    t0 = time.perf_counter()
    prior = build(server, tmp_path, timeout=0.4)
    assert time.perf_counter() - t0 < 5.0
    np.testing.assert_allclose(prior.matrix, expected_matrix(), atol=1e-6)
    rec = json.loads((tmp_path / "cache.jsonl").read_text().splitlines()[0])
    assert "timeout" in rec["failed_attempts"][0]["problem"]


def test_timeout_forever_names_target(server: FakeLLM, tmp_path: Path) -> None:
    server.script = lambda req, i: Reply(content=good_answer(req), delay=1.0)
    with pytest.raises(LLMQueryError, match=r"remote control.*timeout after 0.3 s"):
        build(server, tmp_path, timeout=0.3, max_retries=1)


def test_server_rejecting_response_format_falls_back_to_plain_text(
    server: FakeLLM, tmp_path: Path
) -> None:
    def script(req: dict[str, Any], i: int) -> Reply:
        if "response_format" in req:
            return Reply(status=400, body={"error": {"message": "response_format not supported"}})
        return Reply(content="Sure! " + good_answer(req))

    server.script = script
    sleeps: list[float] = []
    prior = build(server, tmp_path, sleeps)
    np.testing.assert_allclose(prior.matrix, expected_matrix(), atol=1e-6)
    # One rejected request, then every request in plain-text mode; no backoff for the fallback.
    assert "response_format" in server.requests[0]
    assert all("response_format" not in r for r in server.requests[1:])
    assert len(server.requests) == N_QUERIES + 1 and sleeps == []
    assert prior.provenance["structured_output"] == [False]


def test_structured_on_does_not_fall_back(server: FakeLLM, tmp_path: Path) -> None:
    server.script = lambda req, i: Reply(status=400)
    with pytest.raises(LLMQueryError, match="HTTP 400"):
        build(server, tmp_path, structured="on")
    assert len(server.requests) == 1  # a 400 is not retried


def test_auth_error_is_not_retried_and_names_the_env_var(server: FakeLLM, tmp_path: Path) -> None:
    server.script = lambda req, i: Reply(status=401)
    with pytest.raises(LLMQueryError, match=f"HTTP 401.*\\${KEY_ENV}"):
        build(server, tmp_path)
    assert len(server.requests) == 1


# --- key, cache, resume -----------------------------------------------------------------------


def test_api_key_is_sent_but_never_written(
    server: FakeLLM, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(KEY_ENV, SECRET)
    server.script = first_bad_then_good(Reply(status=500, body={"error": {"message": "boom"}}))
    prior = build(server, tmp_path)
    assert all(a == f"Bearer {SECRET}" for a in server.auth)
    save_prior(prior, tmp_path / "prior.json")
    for f in tmp_path.iterdir():
        assert SECRET not in f.read_text(), f
    assert prior.provenance["api_key_env"] == KEY_ENV


def test_missing_key_for_openai_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv(KEY_ENV, raising=False)
    c = LLMConfig(base_url="https://api.openai.com/v1", model="gpt-4o-mini", api_key_env=KEY_ENV)
    with pytest.raises(LLMQueryError, match=f"{KEY_ENV} is empty"):
        build_llm_prior(c, TARGETS, CATS, str(tmp_path / "c.jsonl"), progress=False)


def test_rerun_reuses_cache(server: FakeLLM, tmp_path: Path) -> None:
    a = build(server, tmp_path)
    n = len(server.requests)
    b = build(server, tmp_path)
    assert len(server.requests) == n  # nothing asked again
    np.testing.assert_array_equal(a.matrix, b.matrix)
    assert b.provenance["queries_from_cache"] == N_QUERIES
    # Other settings are other questions: a new temperature is not served from the cache.
    build(server, tmp_path, temperature=0.5)
    assert len(server.requests) == 2 * n


def test_interrupted_run_resumes_without_repeating(server: FakeLLM, tmp_path: Path) -> None:
    # The server breaks for good at the second target: the run stops after k = 2 queries.
    broken = {"on": True}

    def script(req: dict[str, Any], i: int) -> Reply:
        if broken["on"] and target_of(req) == "pan":
            return Reply(status=503)
        return Reply(content=good_answer(req))

    server.script = script
    with pytest.raises(LLMQueryError, match="'pan'.*HTTP 503"):
        build(server, tmp_path)
    done_first = [r for r in server.requests if target_of(r) == "remote control"]
    assert len(done_first) == 2
    broken["on"] = False
    server.requests.clear()
    prior = build(server, tmp_path)
    # Only the second target's two queries are asked again.
    assert [target_of(r) for r in server.requests] == ["pan", "pan"]
    np.testing.assert_allclose(prior.matrix, expected_matrix(), atol=1e-6)
    assert prior.provenance["queries_from_cache"] == 2


def test_torn_cache_line_is_ignored(server: FakeLLM, tmp_path: Path) -> None:
    build(server, tmp_path)
    path = tmp_path / "cache.jsonl"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    server.requests.clear()
    with pytest.warns(UserWarning, match="not JSON"):
        build(server, tmp_path)
    assert len(server.requests) == 1  # only the torn query is asked again


def test_prior_file_round_trip_records_provenance(server: FakeLLM, tmp_path: Path) -> None:
    prior = build(server, tmp_path)
    save_prior(prior, tmp_path / "p.json")
    back = load_prior(tmp_path / "p.json")
    np.testing.assert_allclose(back.matrix, prior.matrix, atol=1e-6)
    assert back.provenance["model"] == "fake-model"
    assert np.asarray(back.provenance["positive_matrix"]).shape == (len(TARGETS), len(CATS))


def test_sanitize_url_drops_credentials() -> None:
    assert sanitize_url("http://user:pw@host:8000/v1/?k=1#x") == "http://host:8000/v1"


def test_unreachable_server_is_retried_then_reported(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    c = LLMConfig(
        base_url=f"http://127.0.0.1:{port}/v1", model="m", api_key_env=KEY_ENV, max_retries=1
    )
    sleeps: list[float] = []
    with pytest.raises(LLMQueryError, match="gave up after 2 attempts.*connection") as ei:
        build_llm_prior(
            c, TARGETS, CATS, str(tmp_path / "c.jsonl"), progress=False, sleep=sleeps.append
        )
    assert len(sleeps) == 1
    # The message names the endpoint it could not reach and the flag that sets it.
    assert f"127.0.0.1:{port}/v1 failed" in str(ei.value) and "--llm-base-url" in str(ei.value)
