"""One client for every OpenAI-compatible LLM/VLM endpoint: concurrency, rate limit, retries, cache, cost, budget.

Requests go through the ``openai`` SDK (its own retries off; ours honour ``Retry-After`` and Gemini's
``retryDelay``). A request is sent only after its worst-case cost (input estimate + ``max_tokens`` output) has
been reserved against the budget, so concurrent requests never cross the cap. API keys are read from the
environment at construction and kept only inside the SDK client.

What is retried: 408/409/429/5xx, timeouts, connection errors and answers that cannot be read (a body that is not
JSON, no text choices). Never: other 4xx, and errors of our own code (a ``TypeError`` in corerl is a bug, raised at
once). Two failures stop later requests before they are sent, so a caller's fallback to more requests (e.g. ``k``
single requests after an ``n=k`` request failed) costs nothing: an authentication, permission or model-not-found
error (401/403/404) stops every later request of the client, and an outage (retries spent on 5xx, 429, timeouts or
connection errors) stops them for ``max_backoff_s`` seconds.
"""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import email.utils
import io
import json
import os
import random
import re
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from corerl.config import ProviderConfig
from corerl.errors import BudgetExceeded, CacheMiss, ConfigError, ParseError, ProviderError
from corerl.feedback.cache import QueryCache, request_key


@dataclass(frozen=True)
class ProviderPreset:
    """Defaults of a provider: endpoint, model, key variable, prices ($ per million tokens)."""

    base_url: str | None
    model: str
    api_key_env: str | None
    price_input: float
    price_output: float


PROVIDERS: dict[str, ProviderPreset] = {
    "openai": ProviderPreset(None, "gpt-4.1-mini", "OPENAI_API_KEY", 0.40, 1.60),
    "gemini": ProviderPreset(
        "https://generativelanguage.googleapis.com/v1beta/openai/", "gemini-2.0-flash", "GEMINI_API_KEY", 0.10, 0.40
    ),
    "vllm": ProviderPreset("http://127.0.0.1:8000/v1", "Qwen/Qwen3-VL-8B-Instruct", None, 0.0, 0.0),
    "sglang": ProviderPreset("http://127.0.0.1:30000/v1", "Qwen/Qwen3-VL-8B-Instruct", None, 0.0, 0.0),
    "ollama": ProviderPreset("http://127.0.0.1:11434/v1", "qwen3-vl:8b", None, 0.0, 0.0),
    "llamacpp": ProviderPreset("http://127.0.0.1:8080/v1", "local", None, 0.0, 0.0),
}


@dataclass
class Resolved:
    """A :class:`ProviderConfig` with the preset's defaults filled in (no key inside)."""

    provider: str
    base_url: str | None
    model: str
    api_key_env: str | None
    price_input: float
    price_output: float


def resolve(config: ProviderConfig) -> Resolved:
    """Fill empty fields of ``config`` from its provider preset."""
    if config.provider not in PROVIDERS:
        raise ConfigError(f"unknown provider {config.provider!r}; valid providers: {', '.join(PROVIDERS)}")
    preset = PROVIDERS[config.provider]
    return Resolved(
        provider=config.provider,
        base_url=config.base_url or preset.base_url,
        model=config.model or preset.model,
        api_key_env=config.api_key_env or preset.api_key_env,
        price_input=preset.price_input if config.price_input_per_mtok < 0 else config.price_input_per_mtok,
        price_output=preset.price_output if config.price_output_per_mtok < 0 else config.price_output_per_mtok,
    )


# -- messages ------------------------------------------------------------------------------------------------------
def png_data_url(image: np.ndarray) -> str:
    """uint8 ``[H, W, 3]`` image -> ``data:image/png;base64,...``."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def user_message(parts: Sequence[str | np.ndarray]) -> dict:
    """One user message from text and images, in order (put a text label before every image)."""
    content = []
    for part in parts:
        if isinstance(part, str):
            content.append({"type": "text", "text": part})
        else:
            content.append({"type": "image_url", "image_url": {"url": png_data_url(part)}})
    return {"role": "user", "content": content}


def count_images(messages: list[dict]) -> int:
    """Image parts in ``messages``."""
    return sum(
        1
        for m in messages
        if isinstance(m.get("content"), list)
        for part in m["content"]
        if part.get("type") == "image_url"
    )


def _input_estimate(messages: list[dict], image_tokens: int) -> int:
    chars = 0
    for m in messages:
        content = m.get("content")
        if isinstance(content, str):
            chars += len(content)
        else:
            chars += sum(len(p.get("text", "")) for p in content)
    return chars // 2 + 16 * len(messages) + image_tokens * count_images(messages)  # 1 token per 2 chars: generous


# -- accounting ----------------------------------------------------------------------------------------------------
@dataclass
class Usage:
    """What a client has spent and seen."""

    requests: int = 0
    retries: int = 0
    failures: int = 0
    cache_hits: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    images_sent: int = 0
    cost_usd: float = 0.0

    def as_dict(self) -> dict:
        """Plain dict for ``summary.json``."""
        return dataclasses.asdict(self)


class Budget:
    """Dollar cap with reservations: ``reserve`` before a request, ``settle`` with the real cost after."""

    def __init__(self, cap_usd: float) -> None:
        self.cap = cap_usd
        self.spent = 0.0
        self.reserved = 0.0
        self._lock = threading.Lock()

    def reserve(self, amount: float) -> None:
        """Hold ``amount`` for a request, or raise :class:`BudgetExceeded` if it could cross the cap."""
        with self._lock:
            if self.spent + self.reserved + amount > self.cap + 1e-12:
                raise BudgetExceeded(
                    f"budget cap ${self.cap:.4f} reached (spent ${self.spent:.4f}, in flight ${self.reserved:.4f}, "
                    f"next request up to ${amount:.4f})"
                )
            self.reserved += amount

    def settle(self, reserved: float, actual: float) -> None:
        """Release a reservation and charge the real cost."""
        with self._lock:
            self.reserved -= reserved
            self.spent += actual


class RateLimiter:
    """At most ``per_minute`` request starts per minute, spaced evenly (0 = unlimited)."""

    def __init__(self, per_minute: float) -> None:
        self.interval = 60.0 / per_minute if per_minute > 0 else 0.0
        self._next = 0.0
        self._lock = threading.Lock()

    async def wait(self) -> None:
        """Sleep until this caller may start a request."""
        if not self.interval:
            return
        with self._lock:
            now = time.monotonic()
            start = max(now, self._next)
            self._next = start + self.interval
        await asyncio.sleep(start - now)


_RETRY_DELAY = re.compile(r'"?retryDelay"?\s*:\s*"(\d+(?:\.\d+)?)s"')


def retry_after_s(response) -> float | None:
    """Server-requested delay: ``retry-after-ms``, ``Retry-After`` (seconds or date) or Gemini's ``retryDelay``."""
    if response is None:
        return None
    headers = response.headers
    if "retry-after-ms" in headers:
        try:
            return float(headers["retry-after-ms"]) / 1000
        except ValueError:
            pass
    if "retry-after" in headers:
        value = headers["retry-after"]
        try:
            return float(value)
        except ValueError:
            date = email.utils.parsedate_to_datetime(value) if value else None
            if date is not None:
                return max(0.0, date.timestamp() - time.time())
    try:
        match = _RETRY_DELAY.search(response.text)
    except Exception:  # noqa: BLE001  (a body that cannot be read has no hint)
        match = None
    return float(match.group(1)) if match else None


@dataclass
class Completion:
    """Answer texts (``n`` choices) and token usage of one request."""

    texts: list[str]
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached: bool = False
    cost_usd: float = 0.0
    key: str = ""


def completion_of(response) -> Completion:
    """Answer texts and token counts of a chat-completion response.

    Raises:
        ParseError: The response holds no text choices or unreadable token counts (a malformed answer: retried).
    """
    choices = getattr(response, "choices", None)
    if not isinstance(choices, list) or not choices:
        raise ParseError("response has no choices")
    texts = [getattr(getattr(choice, "message", None), "content", None) for choice in choices]
    if any(not isinstance(t, str) for t in texts):
        raise ParseError("response has a choice without text")
    usage = getattr(response, "usage", None)
    try:
        tokens = [int(getattr(usage, name, 0) or 0) for name in ("prompt_tokens", "completion_tokens")]
    except (TypeError, ValueError) as err:
        raise ParseError(f"unreadable token usage ({err})") from None
    return Completion(texts, *tokens)


_FATAL = {401: "authentication failed", 403: "permission denied", 404: "model or endpoint not found"}


@dataclass
class Request:
    """A chat request: ``messages`` plus optional ``n`` choices and extra parameters."""

    messages: list[dict]
    n: int = 1
    params: dict = field(default_factory=dict)


class ChatClient:
    """Sends chat requests to an OpenAI-compatible endpoint.

    Args:
        config: Endpoint, retry, rate, budget and cache settings.
        cache_path: Default cache file when ``config.cache_path`` is empty.
        audit_path: JSONL file receiving every request and response (images as sha256 + size), or None.
    """

    def __init__(self, config: ProviderConfig, cache_path: Path | None = None, audit_path: Path | None = None):
        self.config = config
        self.resolved = resolve(config)
        env = self.resolved.api_key_env
        if env:
            key = os.environ.get(env)
            if not key:
                raise ConfigError(f"provider {config.provider!r} needs an API key in the environment variable {env}")
        else:
            key = "EMPTY"  # local servers accept any key
        self._api_key = key
        path = Path(config.cache_path) if config.cache_path else (cache_path or Path("query_cache.sqlite"))
        self.cache = QueryCache(path, config.cache)
        self.budget = Budget(config.budget_usd)
        self.limiter = RateLimiter(config.requests_per_minute)
        self.usage = Usage()
        self.audit_path = audit_path
        self._audit_lock = threading.Lock()
        self.url = _display_url(self.resolved.base_url or "https://api.openai.com/v1")
        self._stopped: str | None = None  # why no request is sent any more (401/403/404)
        self._down: tuple[float, str] | None = None  # (monotonic time until which nothing is sent, why)
        self._stop_lock = threading.Lock()

    def __repr__(self) -> str:  # never show the key
        return f"ChatClient(provider={self.resolved.provider!r}, model={self.resolved.model!r})"

    @property
    def model(self) -> str:
        """The model id requests go to."""
        return self.resolved.model

    def _refusal(self) -> str | None:
        """Why a request must not be sent now (an earlier fatal error or a recent outage), or None."""
        with self._stop_lock:
            if self._stopped is not None:
                return self._stopped
            if self._down is not None:
                until, why = self._down
                if time.monotonic() < until:
                    return f"{why}; no request is sent for {until - time.monotonic():.0f} s more"
                self._down = None
        return None

    def _check_sendable(self) -> None:
        why = self._refusal()
        if why is not None:
            raise ProviderError(f"{self.model} at {self.url}: not sent, {why}")

    def _price(self, prompt_tokens: int, completion_tokens: int) -> float:
        r = self.resolved
        return (prompt_tokens * r.price_input + completion_tokens * r.price_output) / 1e6

    # -- public, synchronous -----------------------------------------------------------------------------------
    def complete(self, request: Request) -> Completion:
        """One request; raises :class:`ProviderError` (or a subclass) when it fails for good."""
        result = self.complete_many([request])[0]
        if isinstance(result, Exception):
            raise result
        return result

    def complete_many(self, requests: Sequence[Request]) -> list[Completion | ProviderError]:
        """Requests run concurrently (``config.concurrency`` at a time); each result is a completion or its error."""
        return asyncio.run(self._run_all(list(requests)))

    # -- async core --------------------------------------------------------------------------------------------
    async def _run_all(self, requests: list[Request]) -> list[Completion | ProviderError]:
        from openai import AsyncOpenAI

        client = AsyncOpenAI(
            api_key=self._api_key,
            base_url=self.resolved.base_url,
            timeout=self.config.timeout_s,
            max_retries=0,
        )
        semaphore = asyncio.Semaphore(self.config.concurrency)

        async def one(request: Request) -> Completion | ProviderError:
            async with semaphore:
                try:
                    return await self._complete(client, request)
                except ProviderError as err:
                    self.usage.failures += 1
                    self._audit(request, None, str(err))
                    return err

        try:
            return await asyncio.gather(*(one(r) for r in requests))
        finally:
            await client.close()

    async def _complete(self, client, request: Request) -> Completion:
        cfg = self.config
        params = {"temperature": cfg.temperature, "max_tokens": cfg.max_tokens, "n": request.n, **request.params}
        key = request_key(self.model, request.messages, params)
        cached = self.cache.get(key)
        if cached is not None:
            self.usage.cache_hits += 1
            self._audit(request, cached, None, key=key, cached=True)
            return Completion(cached["texts"], cached["prompt_tokens"], cached["completion_tokens"], True, 0.0, key)
        if self.cache.mode == "replay":
            raise CacheMiss(f"replay mode: no cached answer for request {key[:12]} (model {self.model})")
        self._check_sendable()
        worst = self._price(_input_estimate(request.messages, cfg.image_tokens), cfg.max_tokens * request.n)
        self.budget.reserve(worst)
        actual = 0.0
        try:
            completion = await self._send(client, request, params)
            actual = completion.cost_usd = self._price(completion.prompt_tokens, completion.completion_tokens)
        finally:
            self.budget.settle(worst, actual)
        completion.key = key
        answer = {
            "texts": completion.texts,
            "prompt_tokens": completion.prompt_tokens,
            "completion_tokens": completion.completion_tokens,
        }
        self.cache.put(key, self.model, answer)
        self.usage.requests += 1
        self.usage.prompt_tokens += completion.prompt_tokens
        self.usage.completion_tokens += completion.completion_tokens
        self.usage.images_sent += count_images(request.messages)
        self.usage.cost_usd += actual
        self._audit(request, answer, None, key=key)
        return completion

    async def _send(self, client, request: Request, params: dict) -> Completion:
        import openai

        cfg = self.config
        last = "no attempt"
        outage = False  # the last failure was the endpoint's (status, timeout, connection), not the answer's
        for attempt in range(cfg.max_retries + 1):
            if attempt:
                self._check_sendable()  # another request may have found the endpoint down meanwhile
            await self.limiter.wait()
            delay = None
            try:
                response = await client.chat.completions.create(model=self.model, messages=request.messages, **params)
                return completion_of(response)
            except openai.APIStatusError as err:
                status = err.status_code
                if status in _FATAL:
                    why = f"HTTP {status} {_FATAL[status]}: {_short(err.message)}"
                    with self._stop_lock:
                        self._stopped = f"an earlier request failed with {why}"
                    raise ProviderError(
                        f"{self.model} at {self.url}: {why} (not retried; the client sends no more requests)"
                    ) from None
                if status not in (408, 409, 429) and status < 500:
                    raise ProviderError(
                        f"{self.model} at {self.url}: HTTP {status} (not retried): {_short(err.message)}"
                    ) from None
                last, outage = f"HTTP {status}", True
                delay = retry_after_s(err.response)
            except openai.APITimeoutError:
                last, outage = f"timeout after {cfg.timeout_s:g} s", True
            except openai.APIConnectionError as err:
                last, outage = f"connection error ({_short(str(err))})", True
            except (openai.APIResponseValidationError, json.JSONDecodeError, ParseError) as err:
                # only the answer's own faults; a TypeError or KeyError of ours is a bug and is raised at once
                last, outage = f"malformed response ({_short(str(err))})", False
            if attempt == cfg.max_retries:
                break
            self.usage.retries += 1
            backoff = min(cfg.max_backoff_s, cfg.backoff_s * 2**attempt) * (1 + 0.25 * random.random())
            await asyncio.sleep(min(cfg.max_backoff_s, delay) if delay is not None else backoff)
        why = f"gave up after {cfg.max_retries + 1} attempts; last: {last}"
        if outage:
            with self._stop_lock:
                self._down = (time.monotonic() + cfg.max_backoff_s, f"the endpoint is down ({why})")
        raise ProviderError(f"{self.model} at {self.url}: {why}")

    # -- audit ---------------------------------------------------------------------------------------------------
    def _audit(self, request: Request, answer: dict | None, error: str | None, key: str = "", cached=False) -> None:
        if self.audit_path is None:
            return
        record = {
            "time": time.time(),
            "model": self.model,
            "key": key,
            "cached": cached,
            "messages": _redact_images(request.messages),
            "n": request.n,
            "answer": answer,
            "error": error,
        }
        with self._audit_lock:
            self.audit_path.parent.mkdir(parents=True, exist_ok=True)
            with self.audit_path.open("a") as f:
                f.write(json.dumps(record) + "\n")

    def close(self) -> None:
        """Close the cache."""
        self.cache.close()

    def check_images(self) -> None:
        """Fail unless the backend reports the colour of a solid red image (text-only servers cannot)."""
        image = np.zeros((32, 32, 3), dtype=np.uint8)
        image[..., 0] = 255
        message = user_message(["Image:", image, "What is the colour of this image? Answer with one word."])
        text = self.complete(Request([message])).texts[0]
        if "red" not in text.lower():
            raise ProviderError(
                f"{self.model} does not seem to see images (asked for the colour of a red image, got {_short(text)!r});"
                " use a vision model or a server started with image support"
            )


def _redact_images(messages: list[dict]) -> list[dict]:
    import hashlib

    out = []
    for m in messages:
        content = m.get("content")
        if isinstance(content, list):
            parts = []
            for p in content:
                if p.get("type") == "image_url":
                    url = p["image_url"]["url"]
                    parts.append(
                        {"type": "image", "sha256": hashlib.sha256(url.encode()).hexdigest(), "chars": len(url)}
                    )
                else:
                    parts.append(p)
            out.append({**m, "content": parts})
        else:
            out.append(m)
    return out


def _display_url(url: str) -> str:
    """``url`` for messages: scheme, host, port and path (no user info or query that could hold a secret)."""
    from urllib.parse import urlsplit

    parts = urlsplit(url)
    host = parts.hostname or ""
    return f"{parts.scheme}://{host}{f':{parts.port}' if parts.port else ''}{parts.path}" if parts.scheme else url


def _short(text: str, limit: int = 200) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + "..."


def check_reachable(config: ProviderConfig, section: str = "", timeout_s: float = 5.0) -> None:
    """One cheap request, ``GET {base_url}/models``, to learn before any work whether the endpoint answers.

    Any HTTP answer means reachable (a 404 too: not every server lists its models), except 401 / 403: the key was
    refused. ``section`` is the config path of ``config`` (``teacher.provider``), named in the messages.

    Raises:
        ConfigError: The provider needs an API key and its environment variable is unset.
        ProviderError: No answer within ``timeout_s`` (refused, unknown host, TLS, timeout) or the key was refused;
            one line with the URL (never the key).
    """
    import http.client
    import urllib.error
    import urllib.request

    resolved = resolve(config)
    env = resolved.api_key_env
    key = os.environ.get(env) if env else "EMPTY"
    if not key:
        raise ConfigError(f"provider {config.provider!r} needs an API key in the environment variable {env}")
    url = (resolved.base_url or "https://api.openai.com/v1").rstrip("/") + "/models"
    shown, where = _display_url(url), f" (--{section.replace('_', '-')}.base-url)" if section else ""
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {key}"}, method="GET")
    try:
        with urllib.request.urlopen(request, timeout=timeout_s):
            return
    except urllib.error.HTTPError as err:
        if err.code in (401, 403):
            sent = f"the API key from {env}" if env else f"the request without a key (--{section}.api-key-env)"
            raise ProviderError(
                f"{resolved.provider} endpoint {shown} refused {sent} (HTTP {err.code} {_FATAL[err.code]})"
            ) from None
        return  # the server answered
    except (urllib.error.URLError, http.client.HTTPException, OSError, ValueError) as err:
        reason = _short(str(getattr(err, "reason", err)) or type(err).__name__, 100)
        raise ProviderError(
            f"cannot reach the {resolved.provider} endpoint {shown} ({reason}; timeout {timeout_s:g} s); "
            f"is the server running and the URL right?{where}"
        ) from None
