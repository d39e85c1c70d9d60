"""LLM source of the prior: any OpenAI-compatible chat-completions endpoint (paper §III-B, Eq. 1).

Works with OpenAI (the paper used ``gpt-4o-mini-2024-07-18``), vLLM, Ollama and the llama.cpp
server through the ``openai`` package. For each target p and polarity (positive / negative Fig. 3
prompt) and sample s, one request; every answer must give a number in [0, 1] for every category.
Bad answers and transient HTTP failures are retried with exponential backoff and jitter; after the
retry limit the build stops with an :class:`LLMQueryError` naming the target and the problem.
Finished queries live in a :class:`~cogrnav.commonsense.cache.QueryCache`, so a re-run resumes.

The API key is read from an environment variable whose *name* is configured; the key itself is
never logged, written to the cache or put into the prior's provenance.
"""

from __future__ import annotations

import json
import os
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal
from urllib.parse import urlsplit, urlunsplit

import numpy as np

from cogrnav.categories import natural_name
from cogrnav.commonsense.cache import QueryCache
from cogrnav.commonsense.parse import AnswerError, parse_likelihoods
from cogrnav.commonsense.prior import Prior
from cogrnav.commonsense.prompts import (
    ANSWER_FORMAT,
    POLARITIES,
    Polarity,
    prompts_hash,
    render_prompt,
    response_format,
    text_hash,
)

# A placeholder key for local servers (vLLM, Ollama, llama.cpp) that do not check one; the openai
# client refuses to start without some key.
_NO_KEY = "not-needed"


@dataclass
class LLMConfig:
    """How to reach the LLM and how to sample it."""

    base_url: str
    """OpenAI-compatible endpoint, e.g. https://api.openai.com/v1 or http://localhost:8000/v1."""
    model: str
    """Model name as the server knows it, e.g. gpt-4o-mini-2024-07-18 (the paper's)."""
    api_key_env: str = "OPENAI_API_KEY"
    """Name of the environment variable holding the API key (the key is never a flag value)."""
    temperature: float = 0.0
    """Sampling temperature of every request."""
    samples: int = 1
    """Requests per prompt; the likelihoods of the samples are averaged."""
    max_retries: int = 4
    """Retries per query after the first attempt (bad answer, 429, 5xx, timeout)."""
    timeout: float = 60.0
    """Seconds before one request counts as timed out (and is retried)."""
    max_tokens: int | None = 1024
    """Answer token limit; an answer cut by it (finish_reason 'length') is retried."""
    backoff_base: float = 1.0
    """First retry waits about this many seconds; each further retry doubles it (with jitter)."""
    backoff_max: float = 30.0
    """Upper bound of one backoff wait, seconds."""
    structured: Literal["auto", "on", "off"] = "auto"
    """JSON-schema structured output: auto = ask, fall back to plain text if the server rejects it."""
    seed: int | None = None
    """Sampling seed sent to the server (seed + sample index); None = do not send one."""


class LLMQueryError(RuntimeError):
    """A query that kept failing (or cannot succeed); names the target, prompt and problem."""


def sanitize_url(url: str) -> str:
    """``url`` without user:password, query and fragment (safe to record in provenance)."""
    parts = urlsplit(url)
    host = parts.hostname or ""
    if parts.port:
        host = f"{host}:{parts.port}"
    return urlunsplit((parts.scheme, host, parts.path.rstrip("/"), "", ""))


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


class _Retryable(Exception):
    """One failed attempt that may succeed when repeated."""

    def __init__(self, problem: str, raw: Any, retry_after: float | None = None) -> None:
        super().__init__(problem)
        self.problem = problem
        self.raw = raw
        self.retry_after = retry_after


class ChatClient:
    """Queries one endpoint with validation, retries and structured-output fallback.

    ``sleep`` and ``rng`` are injectable so tests run the real retry path without waiting.
    """

    def __init__(
        self,
        cfg: LLMConfig,
        sleep: Callable[[float], None] = time.sleep,
        rng: random.Random | None = None,
    ) -> None:
        try:
            import openai
        except ImportError:
            from cogrnav.errors import UsageError

            raise UsageError(
                "the llm source needs the openai client: pip install 'cogrnav[llm]'"
            ) from None

        self.cfg = cfg
        self.sleep = sleep
        self.rng = rng or random.Random()
        self.endpoint = sanitize_url(cfg.base_url)
        self.endpoint_host = urlsplit(cfg.base_url).hostname or ""
        key = os.environ.get(cfg.api_key_env, "")
        if not key and self.endpoint_host == "api.openai.com":
            raise LLMQueryError(
                f"the environment variable {cfg.api_key_env} is empty; api.openai.com needs a "
                f"key: `export {cfg.api_key_env}=sk-...` (never pass it as a flag)"
            )
        # max_retries=0: retries are ours (validation errors must be retried too, with one limit).
        self._client = openai.OpenAI(
            base_url=cfg.base_url, api_key=key or _NO_KEY, timeout=cfg.timeout, max_retries=0
        )
        self._openai = openai
        # None = not known yet; False once the server rejected response_format.
        self.structured_ok: bool | None = {"auto": None, "on": True, "off": False}[cfg.structured]
        self.used_structured: set[bool] = set()
        self.n_requests = 0

    def _backoff(self, attempt: int, retry_after: float | None) -> float:
        # Exponential backoff with "equal jitter": half fixed, half random, so parallel users of
        # one server do not retry in lock-step; a server's Retry-After is honoured (capped).
        base = min(self.cfg.backoff_max, self.cfg.backoff_base * 2**attempt)
        delay = base * (0.5 + 0.5 * self.rng.random())
        if retry_after is not None:
            delay = max(delay, min(retry_after, self.cfg.backoff_max))
        return delay

    def _request(
        self, prompt: str, categories: Sequence[str], sample: int
    ) -> tuple[dict[str, float], dict[str, Any], bool]:
        """One HTTP request -> (likelihoods, raw response, structured?). Raises _Retryable,
        LLMQueryError (permanent) or _StructuredRejected."""
        o = self._openai
        structured = self.structured_ok is not False
        kwargs: dict[str, Any] = {
            "model": self.cfg.model,
            "messages": [{"role": "user", "content": prompt}],
            "temperature": self.cfg.temperature,
        }
        if self.cfg.max_tokens is not None:
            kwargs["max_tokens"] = self.cfg.max_tokens
        if self.cfg.seed is not None:
            kwargs["seed"] = self.cfg.seed + sample
        if structured:
            kwargs["response_format"] = response_format(categories)
        self.n_requests += 1
        try:
            resp = self._client.chat.completions.create(**kwargs)
        except o.APITimeoutError:
            raise _Retryable(f"timeout after {self.cfg.timeout} s", None) from None
        except o.APIConnectionError as e:
            raise _Retryable(
                f"connection to {self.endpoint} failed ({e}); is the server running there? "
                "check --llm-base-url",
                None,
            ) from None
        except o.APIStatusError as e:
            body = _body(e)
            code = e.status_code
            if code in (400, 422) and structured and self.cfg.structured == "auto":
                raise _StructuredRejected(body) from None
            if code == 429 or code == 408 or code >= 500:
                ra = e.response.headers.get("retry-after")
                try:
                    retry_after = float(ra) if ra is not None else None
                except ValueError:
                    retry_after = None
                raise _Retryable(f"HTTP {code}", body, retry_after) from None
            hint = {
                401: f"check the key in ${self.cfg.api_key_env}",
                403: f"the key in ${self.cfg.api_key_env} may not access this model",
                404: f"check --llm-base-url ({self.endpoint}) and --llm-model ({self.cfg.model})",
            }.get(code, "the server rejected the request")
            raise LLMQueryError(f"HTTP {code} ({hint}): {json.dumps(body)[:300]}") from None
        raw = resp.model_dump(mode="json")
        if not resp.choices:
            raise _Retryable("answer has no choices", raw)
        choice = resp.choices[0]
        if choice.finish_reason == "length":
            raise _Retryable(
                f"truncated answer (finish_reason 'length' at max_tokens={self.cfg.max_tokens})",
                raw,
            )
        msg = choice.message
        refusal = getattr(msg, "refusal", None)
        if refusal:
            raise _Retryable(f"refusal: {str(refusal)[:200]!r}", raw)
        if choice.finish_reason == "content_filter":
            raise _Retryable("refusal: the server's content filter stopped the answer", raw)
        text = msg.content or ""
        if not text.strip():
            raise _Retryable("empty answer", raw)
        try:
            values = parse_likelihoods(text, categories)
        except AnswerError as e:
            raise _Retryable(str(e), raw) from None
        return values, raw, structured

    def query(
        self, target: str, categories: Sequence[str], polarity: Polarity, sample: int = 0
    ) -> tuple[dict[str, float], dict[str, Any]]:
        """Likelihoods {category: [0, 1]} for one (target, polarity, sample), with retries.

        Returns the values and a record for the cache (raw response, failed attempts, settings).
        """
        prompt = render_prompt(target, categories, polarity)
        what = f"target {natural_name(target)!r} ({target}), {polarity} prompt, sample {sample}"
        log: list[dict[str, Any]] = []
        attempt = 0
        while True:
            try:
                values, raw, structured = self._request(prompt, categories, sample)
            except _StructuredRejected as e:
                # Not counted as a retry: the server simply lacks json_schema support.
                self.structured_ok = False
                log.append(
                    {"attempt": attempt, "problem": "response_format rejected", "raw": e.raw}
                )
                continue
            except _Retryable as e:
                log.append({"attempt": attempt, "problem": e.problem, "raw": e.raw})
                if attempt >= self.cfg.max_retries:
                    raise LLMQueryError(
                        f"{what}: gave up after {attempt + 1} attempts; last problem: {e.problem}"
                    ) from None
                self.sleep(self._backoff(attempt, e.retry_after))
                attempt += 1
                continue
            except LLMQueryError as e:
                raise LLMQueryError(f"{what}: {e}") from None
            if structured:
                self.structured_ok = True
            self.used_structured.add(structured)
            record = {
                "target": target,
                "polarity": polarity,
                "sample": sample,
                "prompt_hash": text_hash(prompt),
                "structured_output": structured,
                "attempts": attempt + 1,
                "failed_attempts": log,
                "raw": raw,
                "likelihoods": values,
            }
            return values, record


class _StructuredRejected(Exception):
    def __init__(self, raw: Any) -> None:
        super().__init__("response_format rejected")
        self.raw = raw


def _body(e: Any) -> Any:
    """The error body of an APIStatusError as JSON-able data (never includes request headers)."""
    try:
        return e.response.json()
    except Exception:
        return e.response.text[:1000]


def query_key(cfg: LLMConfig, endpoint: str, prompt_hash: str, sample: int) -> str:
    """Cache key: the same question, to the same model at the same endpoint and settings."""
    return text_hash(
        json.dumps(
            [cfg.model, endpoint, prompt_hash, cfg.temperature, cfg.max_tokens, cfg.seed, sample]
        )
    )


def build_llm_prior(
    cfg: LLMConfig,
    targets: Sequence[str],
    categories: Sequence[str],
    cache_path: str,
    progress: bool = True,
    sleep: Callable[[float], None] = time.sleep,
    rng: random.Random | None = None,
) -> Prior:
    """Eq. (1): M[p, o] = mean_s LLM_pos(p, o) - mean_s LLM_neg(p, o), queried or from the cache.

    Raises :class:`LLMQueryError` on the first query that fails for good; the queries finished so
    far stay in the cache and are not repeated by the next run.
    """
    from tqdm import tqdm

    if cfg.samples < 1:
        raise ValueError(f"samples must be >= 1, got {cfg.samples}")
    client = ChatClient(cfg, sleep=sleep, rng=rng)
    cache = QueryCache(cache_path)
    T, C = len(targets), len(categories)
    pos = np.zeros((T, C), np.float64)
    neg = np.zeros((T, C), np.float64)
    served_models: set[str] = set()
    structured: set[bool] = set()
    n_cached = 0
    jobs = [(ti, pol, s) for ti in range(T) for pol in POLARITIES for s in range(cfg.samples)]
    bar = tqdm(jobs, desc=f"LLM {cfg.model}", unit="query", disable=not progress)
    for ti, pol, s in bar:
        target = targets[ti]
        phash = text_hash(render_prompt(target, categories, pol))
        key = query_key(cfg, client.endpoint, phash, s)
        rec = cache.get(key)
        if rec is not None:
            n_cached += 1
        else:
            try:
                _, rec = client.query(target, categories, pol, s)
            except LLMQueryError as e:
                cache.append(
                    {
                        "key": key,
                        "status": "failed",
                        "date": _now(),
                        "model": cfg.model,
                        "endpoint": client.endpoint,
                        "target": target,
                        "polarity": pol,
                        "sample": s,
                        "prompt_hash": phash,
                        "error": str(e),
                    }
                )
                bar.close()
                raise
            rec = {
                "key": key,
                "status": "ok",
                "date": _now(),
                "model": cfg.model,
                "endpoint": client.endpoint,
                "endpoint_host": client.endpoint_host,
                "temperature": cfg.temperature,
                "max_tokens": cfg.max_tokens,
                "seed": cfg.seed,
                **rec,
            }
            cache.append(rec)
        vals = rec["likelihoods"]
        missing = [c for c in categories if c not in vals]
        if missing:  # a hand-edited or foreign cache line; never fill it in
            raise LLMQueryError(f"{cache_path}: cached record {key} lacks {missing}")
        row = np.array([float(vals[c]) for c in categories])
        (pos if pol == "positive" else neg)[ti] += row / cfg.samples
        structured.add(bool(rec.get("structured_output")))
        raw = rec.get("raw")
        if isinstance(raw, dict) and raw.get("model"):
            served_models.add(str(raw["model"]))
    bar.close()
    matrix = np.clip(pos - neg, -1.0, 1.0).astype(np.float32)
    provenance: dict[str, Any] = {
        "source": "llm",
        "label": f"LLM {cfg.model} @ {client.endpoint_host} (Fig. 3 COT prompts, Eq. 1)",
        "stand_in": False,
        "model": cfg.model,
        "served_models": sorted(served_models),
        "endpoint": client.endpoint,
        "endpoint_host": client.endpoint_host,
        "api_key_env": cfg.api_key_env,
        "created": _now(),
        "prompts": "paper Fig. 3 COT positive/negative prompts, verbatim, + answer-format line",
        "answer_format": ANSWER_FORMAT,
        "prompt_hash": prompts_hash(targets, categories),
        "sampling": {
            "temperature": cfg.temperature,
            "samples": cfg.samples,
            "max_tokens": cfg.max_tokens,
            "seed": cfg.seed,
        },
        "structured_output": sorted(structured),
        "cache": str(cache_path),
        "queries": len(jobs),
        "queries_from_cache": n_cached,
        "formula": "M = mean_s LLM_pos - mean_s LLM_neg (Eq. 1)",
        "positive_matrix": np.round(pos, 6).tolist(),
        "negative_matrix": np.round(neg, 6).tolist(),
    }
    return Prior(list(targets), list(categories), matrix, provenance)
