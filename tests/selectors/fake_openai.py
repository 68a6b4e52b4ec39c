"""A small OpenAI-compatible chat server on 127.0.0.1 with scripted replies (tests only).

``FakeOpenAI(script)`` serves ``POST /v1/chat/completions`` and ``GET /v1/models``.
``script(request, n)`` gets the parsed JSON request and the 0-based call number and
returns either a reply string, or a ``Scripted(...)``:

* ``text`` with ``reasoning`` (a ``reasoning_content`` field beside the answer, as
  DeepSeek-R1 and vLLM's reasoning parsers return it);
* ``status`` / ``headers`` / ``delay_s`` for errors and slow replies;
* ``body`` (a dict sent as JSON) or ``raw`` (bytes sent as they are, with
  ``content_type``) for bodies that are not chat completions.

``models`` is what ``GET /v1/models`` answers: a list of model names (default
``["fake"]``), a ``Scripted`` (e.g. ``Scripted(delay_s=30)`` for a server that never
answers), or None for 404. Every chat request is kept in ``requests`` (and every
models request counted in ``model_requests``). It listens on 127.0.0.1 only.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


@dataclass
class Scripted:
    text: str | None = None
    status: int = 200
    delay_s: float = 0.0
    headers: dict = field(default_factory=dict)
    body: dict | None = None
    raw: bytes | None = None
    content_type: str = "application/json"
    reasoning: str | None = None


def completion(req: dict, k: int, out: Scripted) -> dict:
    message = {"role": "assistant", "content": out.text}
    if out.reasoning is not None:
        message["reasoning_content"] = out.reasoning
    return {
        "id": f"chatcmpl-{k}",
        "object": "chat.completion",
        "created": 0,
        "model": req.get("model", "fake"),
        "choices": [{"index": 0, "message": message, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
    }


class FakeOpenAI:
    def __init__(self, script, *, models=("fake",)):
        self.script = script
        self.models = models
        self.requests: list[dict] = []
        self.model_requests = 0
        self._lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):  # quiet
                pass

            def _send(self, out: Scripted, data: bytes) -> None:
                if out.delay_s:
                    time.sleep(out.delay_s)
                try:
                    self.send_response(out.status)
                    self.send_header("content-type", out.content_type)
                    self.send_header("content-length", str(len(data)))
                    for h, v in out.headers.items():
                        self.send_header(h, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client timed out and went away

            def do_GET(self):
                with outer._lock:
                    outer.model_requests += 1
                m = outer.models
                if not self.path.rstrip("/").endswith("/models") or m is None:
                    return self._send(Scripted(status=404), b'{"error": "not found"}')
                if isinstance(m, Scripted):
                    return self._send(m, m.raw or b'{"object": "list", "data": []}')
                data = [{"id": name, "object": "model"} for name in m]
                self._send(Scripted(), json.dumps({"object": "list", "data": data}).encode())

            def do_POST(self):
                n = int(self.headers.get("content-length", 0))
                req = json.loads(self.rfile.read(n) or b"{}")
                with outer._lock:
                    k = len(outer.requests)
                    outer.requests.append(req)
                out = outer.script(req, k)
                if isinstance(out, str):
                    out = Scripted(text=out)
                if out.raw is not None:
                    data = out.raw
                elif out.status == 200:
                    data = json.dumps(out.body or completion(req, k, out)).encode()
                else:
                    body = out.body or {"error": {"message": f"scripted {out.status}", "type": "x"}}
                    data = json.dumps(body).encode()
                self._send(out, data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()
