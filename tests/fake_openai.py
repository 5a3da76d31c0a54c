"""A fake OpenAI-compatible chat server on 127.0.0.1 for tests: scripted replies and every fault we handle."""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class FakeOpenAI:
    """Serves ``POST /v1/chat/completions``.

    Each request pops the next scripted action (then falls back to ``responder(body) -> text``; a list of texts
    gives one per choice when ``n > 1``):
    ``("reply", text)``, ``("status", code, headers, body)``, ``("slow", seconds, text)``, ``("drop",)``,
    ``("malformed",)`` (a body that is not JSON), ``("json", body)`` (any JSON body with status 200).
    """

    def __init__(self, responder=None) -> None:
        self.script: deque = deque()
        self.responder = responder or (lambda body: "ok")
        self.requests: list[dict] = []
        self.headers: list[dict] = []
        self.in_flight = 0
        self.max_in_flight = 0
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args) -> None:  # quiet
                pass

            def do_POST(self) -> None:  # noqa: N802
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                with server._lock:
                    server.requests.append(body)
                    server.headers.append(dict(self.headers))
                    action = server.script.popleft() if server.script else ("reply", None)
                    server.in_flight += 1
                    server.max_in_flight = max(server.max_in_flight, server.in_flight)
                try:
                    self._act(action, body)
                finally:
                    with server._lock:
                        server.in_flight -= 1

            def _send(self, code: int, payload: bytes, headers: dict | None = None) -> None:
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(payload)

            def _act(self, action, body) -> None:
                kind = action[0]
                if kind == "status":
                    _, code, headers, payload = action
                    self._send(code, json.dumps(payload or {"error": {"message": "scripted"}}).encode(), headers)
                elif kind == "drop":
                    self.close_connection = True
                    self.connection.shutdown(2)
                elif kind == "malformed":
                    self._send(200, b'{"choices": [ this is not json')
                elif kind == "json":
                    self._send(200, json.dumps(action[1]).encode())
                else:
                    if kind == "slow":
                        time.sleep(action[1])
                    text = action[-1] if action[-1] is not None else server.responder(body)
                    n = body.get("n", 1)
                    texts = (text * n)[:n] if isinstance(text, list) else [text] * n  # a list: one text per choice
                    reply = {
                        "id": "fake",
                        "object": "chat.completion",
                        "created": 0,
                        "model": body["model"],
                        "choices": [
                            {"index": i, "message": {"role": "assistant", "content": t}, "finish_reason": "stop"}
                            for i, t in enumerate(texts)
                        ],
                        "usage": {"prompt_tokens": 100, "completion_tokens": 20, "total_tokens": 120},
                    }
                    self._send(200, json.dumps(reply).encode())

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop serving."""
        self.httpd.shutdown()
        self.httpd.server_close()
