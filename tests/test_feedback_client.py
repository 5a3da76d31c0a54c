"""The LLM/VLM client over real HTTP against a fake OpenAI-compatible server on loopback."""

import json
import threading
import time

import numpy as np
import pytest

from corerl.config import ProviderConfig
from corerl.errors import BudgetExceeded, CacheMiss, ConfigError, ProviderError
from corerl.feedback.client import ChatClient, Request, retry_after_s, user_message
from tests.fake_openai import FakeOpenAI

SECRET = "sk-test-secret-do-not-log-0123456789"


@pytest.fixture
def server():
    fake = FakeOpenAI()
    yield fake
    fake.close()


@pytest.fixture(autouse=True)
def _key(monkeypatch):
    monkeypatch.setenv("FAKE_KEY", SECRET)


def make_client(server, tmp_path, **overrides) -> ChatClient:
    settings = dict(
        provider="vllm",
        base_url=server.url,
        model="fake-vlm",
        api_key_env="FAKE_KEY",
        backoff_s=0.01,
        max_backoff_s=2.0,
        timeout_s=5.0,
        price_input_per_mtok=1.0,
        price_output_per_mtok=2.0,
    )
    config = ProviderConfig(**{**settings, **overrides})
    return ChatClient(config, tmp_path / "cache.sqlite", tmp_path / "audit.jsonl")


def ask(text="hello"):
    return Request([{"role": "user", "content": text}])


def test_reply_usage_and_cost(server, tmp_path):
    client = make_client(server, tmp_path)
    server.script.append(("reply", "hi there"))
    out = client.complete(ask())
    assert out.texts == ["hi there"]
    assert (out.prompt_tokens, out.completion_tokens) == (100, 20)
    assert client.usage.cost_usd == pytest.approx((100 * 1.0 + 20 * 2.0) / 1e6)
    assert {k.lower(): v for k, v in server.headers[0].items()}["authorization"] == f"Bearer {SECRET}"


def test_retry_after_header_is_honoured(server, tmp_path):
    client = make_client(server, tmp_path)
    server.script.extend([("status", 429, {"Retry-After": "1"}, None), ("reply", "done")])
    start = time.monotonic()
    assert client.complete(ask()).texts == ["done"]
    assert time.monotonic() - start >= 0.95
    assert client.usage.retries == 1 and len(server.requests) == 2


def test_gemini_retry_delay_in_body_is_honoured(server, tmp_path):
    client = make_client(server, tmp_path)
    body = [
        {
            "error": {
                "code": 429,
                "status": "RESOURCE_EXHAUSTED",
                "details": [{"@type": "type.googleapis.com/google.rpc.RetryInfo", "retryDelay": "1s"}],
            }
        }
    ]
    server.script.extend([("status", 429, {}, body), ("reply", "done")])
    start = time.monotonic()
    assert client.complete(ask()).texts == ["done"]
    assert time.monotonic() - start >= 0.95


@pytest.mark.parametrize(
    "fault",
    [("status", 500, {}, None), ("status", 503, {}, None), ("slow", 1.5, "late"), ("drop",), ("malformed",)],
    ids=["500", "503", "timeout", "dropped", "malformed"],
)
def test_transient_faults_are_retried(server, tmp_path, fault):
    client = make_client(server, tmp_path, timeout_s=0.5)
    server.script.extend([fault, fault, ("reply", "recovered")])
    assert client.complete(ask()).texts == ["recovered"]
    assert client.usage.retries == 2
    assert len(server.requests) == 3


@pytest.mark.parametrize("code", [400, 401, 403, 404, 422])
def test_misuse_4xx_is_not_retried(server, tmp_path, code):
    client = make_client(server, tmp_path)
    server.script.append(("status", code, {}, None))
    with pytest.raises(ProviderError, match=f"HTTP {code}"):
        client.complete(ask())
    assert len(server.requests) == 1


def test_gives_up_after_max_retries(server, tmp_path):
    client = make_client(server, tmp_path, max_retries=2)
    server.script.extend([("status", 500, {}, None)] * 5)
    with pytest.raises(ProviderError, match="gave up after 3 attempts"):
        client.complete(ask())
    assert len(server.requests) == 3


def test_budget_cap_holds_under_16_concurrent_requests(server, tmp_path):
    # each request reserves (chars/2 + 16 + 1000 completion tokens) at $1/$2 per Mtok; cap fits 5 reservations
    client = make_client(server, tmp_path, max_tokens=1000, concurrency=16, cache="off")
    per_request = ((len("q00") // 2 + 16) * 1.0 + 1000 * 2.0) / 1e6
    client.budget.cap = 5.5 * per_request
    together = threading.Barrier(5, timeout=20)  # each answer waits for 5 requests in flight: load cannot serialise
    server.responder = lambda body: (together.wait(), "ok")[1]
    results = client.complete_many([ask(f"q{i:02d}") for i in range(16)])
    sent = [r for r in results if not isinstance(r, Exception)]
    refused = [r for r in results if isinstance(r, BudgetExceeded)]
    assert len(sent) == 5 and len(refused) == 11
    assert len(server.requests) == 5
    assert client.budget.spent <= client.budget.cap
    assert server.max_in_flight == 5  # they really ran concurrently


def test_concurrency_limit(server, tmp_path):
    client = make_client(server, tmp_path, concurrency=3, cache="off")
    together = threading.Barrier(3, timeout=20)  # answers come in rounds of 3 requests in flight
    server.responder = lambda body: (together.wait(), "ok")[1]
    client.complete_many([ask(str(i)) for i in range(9)])
    assert server.max_in_flight == 3


def test_client_side_rate_limit_spaces_requests(server, tmp_path):
    client = make_client(server, tmp_path, requests_per_minute=600, concurrency=8, cache="off")  # one per 0.1 s
    start = time.monotonic()
    client.complete_many([ask(str(i)) for i in range(6)])
    assert time.monotonic() - start >= 0.5 and len(server.requests) == 6


def test_cache_replay_reproduces_answers_with_zero_requests(server, tmp_path):
    client = make_client(server, tmp_path)
    server.responder = lambda body: f"answer to {body['messages'][0]['content']}"
    first = [c.texts for c in client.complete_many([ask(f"q{i}") for i in range(4)])]
    client.close()
    seen = len(server.requests)
    replay = make_client(server, tmp_path, cache="replay")
    again = [c.texts for c in replay.complete_many([ask(f"q{i}") for i in range(4)])]
    assert again == first
    assert len(server.requests) == seen
    assert replay.usage.cache_hits == 4 and replay.usage.cost_usd == 0
    with pytest.raises(CacheMiss):
        replay.complete(ask("never asked"))
    assert len(server.requests) == seen


def test_api_key_never_written(server, tmp_path):
    client = make_client(server, tmp_path)
    client.complete(ask())
    client.complete(ask())  # cache hit, audited too
    server.script.append(("status", 400, {}, None))
    with pytest.raises(ProviderError):
        client.complete(ask("bad"))
    client.close()
    for path in tmp_path.rglob("*"):
        if path.is_file():
            assert SECRET.encode() not in path.read_bytes(), path
    assert SECRET not in repr(client)
    lines = [json.loads(line) for line in (tmp_path / "audit.jsonl").read_text().splitlines()]
    assert [r["cached"] for r in lines] == [False, True, False] and lines[2]["error"]


def test_missing_key_is_a_config_error(monkeypatch, tmp_path):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(ConfigError, match="OPENAI_API_KEY"):
        ChatClient(ProviderConfig(provider="openai"), tmp_path / "c.sqlite")


def test_image_check_rejects_text_only_backend(server, tmp_path):
    def responder(body):
        has_image = any(p.get("type") == "image_url" for p in body["messages"][0]["content"])
        return "Red." if has_image and server.sees_images else "I cannot tell; there is no image."

    server.responder = responder
    server.sees_images = True
    make_client(server, tmp_path, cache="off").check_images()
    server.sees_images = False
    with pytest.raises(ProviderError, match="does not seem to see images"):
        make_client(server, tmp_path, cache="off").check_images()


def test_images_are_data_urls_with_a_label_before_each():
    message = user_message(["Start:", np.zeros((4, 4, 3), np.uint8), "Goal:", np.ones((4, 4, 3), np.uint8)])
    kinds = [p["type"] for p in message["content"]]
    assert kinds == ["text", "image_url", "text", "image_url"]
    assert message["content"][1]["image_url"]["url"].startswith("data:image/png;base64,")


def test_retry_after_parsing():
    class R:
        def __init__(self, headers, text=""):
            self.headers, self.text = headers, text

    assert retry_after_s(R({"retry-after-ms": "250"})) == 0.25
    assert retry_after_s(R({"retry-after": "3"})) == 3.0
    assert retry_after_s(R({}, '{"retryDelay": "7s"}')) == 7.0
    assert retry_after_s(R({})) is None


# -- what stops at once, and what a caller's fallback may still cost ------------------------------------------------
def ask_k(k, text="write code"):
    return Request([{"role": "user", "content": text}], n=k)


@pytest.mark.parametrize("code", [401, 403, 404])
def test_fatal_errors_stop_the_client_before_a_fallback_sends_more(server, tmp_path, code):
    client = make_client(server, tmp_path, cache="off")
    server.script.append(("status", code, {}, None))
    with pytest.raises(ProviderError, match=f"HTTP {code}") as err:
        client.complete(ask_k(4))
    assert server.url in str(err.value)
    # what LLMProposer does after an n=k request fails: k single requests; none may be sent
    results = client.complete_many([ask(f"single {i}") for i in range(4)])
    assert all(isinstance(r, ProviderError) and "not sent" in str(r) and f"HTTP {code}" in str(r) for r in results)
    assert len(server.requests) == 1 and client.usage.retries == 0


def test_a_proposer_on_a_bad_key_sends_one_request(server, tmp_path):
    from corerl.rewards.proposers import LLMProposer
    from corerl.tasks import task_spec

    client = make_client(server, tmp_path, cache="off")
    server.script.append(("status", 401, {}, {"error": {"message": "Incorrect API key provided"}}))
    with pytest.raises(ProviderError, match="HTTP 401"):
        LLMProposer(client).propose(task_spec("metaworld/hammer"), None, None, 4)
    assert len(server.requests) == 1


def test_an_outage_is_one_error_naming_the_url_not_k_more_requests(server, tmp_path):
    from corerl.rewards.proposers import LLMProposer
    from corerl.tasks import task_spec

    client = make_client(server, tmp_path, cache="off", max_retries=2)
    server.script.extend([("status", 503, {}, None)] * 20)
    with pytest.raises(ProviderError, match="gave up after 3 attempts; last: HTTP 503") as err:
        LLMProposer(client).propose(task_spec("metaworld/hammer"), None, None, 4)
    assert server.url in str(err.value)
    assert len(server.requests) == 3  # the n=4 request and its 2 retries; no single-request fallback


def test_connection_refused_is_one_error_naming_the_url(tmp_path):
    from corerl.rewards.proposers import LLMProposer
    from corerl.tasks import task_spec

    closed = FakeOpenAI()
    closed.close()  # nothing listens on its port any more: connection refused
    client = make_client(closed, tmp_path, cache="off", max_retries=2)
    start = time.monotonic()
    with pytest.raises(ProviderError, match="connection error") as err:
        LLMProposer(client).propose(task_spec("metaworld/hammer"), None, None, 4)
    assert closed.url in str(err.value)
    assert client.usage.retries == 2  # the fallback's 4 requests were refused before any attempt
    assert time.monotonic() - start < 5


def test_after_an_outage_requests_are_sent_again_once_the_backoff_has_passed(server, tmp_path, monkeypatch):
    import types

    import corerl.feedback.client as client_module

    # the client's clock is moved by hand, so a loaded machine cannot outlast the 60 s window between the calls
    offset = [0.0]
    clock = types.SimpleNamespace(**{k: getattr(time, k) for k in ("time", "sleep", "perf_counter")})
    clock.monotonic = lambda: time.monotonic() + offset[0]
    monkeypatch.setattr(client_module, "time", clock)
    client = make_client(server, tmp_path, cache="off", max_retries=1, max_backoff_s=60.0)
    server.script.extend([("status", 500, {}, None)] * 2)
    with pytest.raises(ProviderError, match="gave up"):
        client.complete(ask("a"))
    offset[0] = 59.0
    with pytest.raises(ProviderError, match="not sent"):
        client.complete(ask("b"))
    assert len(server.requests) == 2
    offset[0] = 61.0
    assert client.complete(ask("c")).texts == ["ok"]
    assert len(server.requests) == 3


def test_a_server_rejecting_n_above_1_still_gets_single_requests(server, tmp_path):
    # a 400 is about one request (here its n); unlike 401/403/404 it does not stop the client
    from corerl.rewards.proposers import LLMProposer
    from corerl.tasks import task_spec

    client = make_client(server, tmp_path, cache="off")
    server.script.append(("status", 400, {}, {"error": {"message": "n > 1 is not supported"}}))
    answers = LLMProposer(client).propose(task_spec("metaworld/hammer"), None, None, 3)
    assert len(answers) == 3 and [r["n"] for r in server.requests] == [3, 1, 1, 1]


def test_a_bad_request_does_not_stop_other_requests(server, tmp_path):
    client = make_client(server, tmp_path, cache="off")
    server.script.append(("status", 400, {}, None))
    with pytest.raises(ProviderError, match="HTTP 400"):
        client.complete(ask("too long"))
    assert client.complete(ask("fine")).texts == ["ok"]
    assert len(server.requests) == 2


@pytest.mark.parametrize("target", ["completion_of", "Completion"])
def test_a_bug_of_ours_is_raised_at_once_not_retried_as_a_malformed_answer(server, tmp_path, monkeypatch, target):
    from corerl.feedback import client as client_module

    def broken(*args, **kwargs):
        raise TypeError("bug injected into the response parser")

    monkeypatch.setattr(client_module, target, broken)
    client = make_client(server, tmp_path, cache="off")
    with pytest.raises(TypeError, match="bug injected"):
        client.complete(ask())
    assert len(server.requests) == 1 and client.usage.retries == 0


@pytest.mark.parametrize(
    "body",
    [
        {"choices": []},
        {"choices": [{"index": 0, "message": {"role": "assistant", "content": None}, "finish_reason": "stop"}]},
        {"id": "x", "object": "chat.completion"},
    ],
    ids=["no-choices", "null-content", "no-choices-field"],
)
def test_an_unreadable_answer_is_retried(server, tmp_path, body):
    client = make_client(server, tmp_path, cache="off")
    server.script.extend([("json", body), ("reply", "fine")])
    assert client.complete(ask()).texts == ["fine"]
    assert client.usage.retries == 1 and len(server.requests) == 2
