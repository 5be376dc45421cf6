"""A real local HTTP server that speaks the OpenAI chat-completions and embeddings APIs, with deterministic answers,
for the tests of the vision-language model client, `pool describe --auto`, `predict` and `evaluate --method
exp-force`. No test here reaches the network.

Answers:
- a chat whose text shows examples (``Measured F* = X N``) is a force request: the answer is the JSON the prompt
  asks for, with the mean of the examples' forces and a reasoning naming how many there were;
- any other chat is a description request: the answer is derived from the bytes of the last image in it;
- an embeddings request gets, per text, a bag of its words hashed into 32 dimensions (as floats or base64, as asked).

Error modes, chosen by the request: the API key ``refused`` gets 401; the model ``text-only`` gets the 400 a
server gives a model without image input when a chat holds an image; the model ``missing`` gets 404; the model
``flaky`` gets 503 on the first try of every request (the client retries); the model ``slow`` answers after
SLOW_S seconds.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import socket
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest

_FORCE = re.compile(r"Measured F\* = (\d+(?:\.\d+)?) N")
EMBEDDING_DIM = 32
SLOW_S = 2.0


def description_of(image_bytes: bytes) -> str:
    """The server's description of an image: a fingerprint of its bytes."""
    return f"A test object, fingerprint {hashlib.sha256(image_bytes).hexdigest()[:8]}."


def embedding_of(text: str) -> list[float]:
    """The server's embedding of a text: its words hashed into EMBEDDING_DIM counts."""
    vector = [0.0] * EMBEDDING_DIM
    for word in re.findall(r"[a-z0-9]+", text.lower()):
        vector[int(hashlib.sha256(word.encode()).hexdigest(), 16) % EMBEDDING_DIM] += 1.0
    return vector


@dataclass
class FakeVlm:
    """The running server: its base URL (``http://127.0.0.1:PORT/v1``) and every request it was sent."""

    url: str
    requests: list[dict[str, Any]] = field(default_factory=list)
    seen: set[str] = field(default_factory=set)

    description_of = staticmethod(description_of)
    embedding_of = staticmethod(embedding_of)

    def count(self, path: str) -> int:
        """How many requests went to path (``/v1/chat/completions`` or ``/v1/embeddings``)."""
        return sum(1 for r in self.requests if r["path"] == path)


def _parts(body: dict[str, Any]) -> tuple[list[str], list[bytes]]:
    texts: list[str] = []
    images: list[bytes] = []
    for message in body.get("messages", []):
        content = message.get("content")
        for part in content if isinstance(content, list) else [{"type": "text", "text": str(content)}]:
            if part.get("type") == "text":
                texts.append(part["text"])
            elif part.get("type") == "image_url":
                images.append(base64.b64decode(part["image_url"]["url"].split(",", 1)[1]))
    return texts, images


def _chat_answer(body: dict[str, Any]) -> str:
    texts, images = _parts(body)
    forces = [float(f) for text in texts for f in _FORCE.findall(text)]
    if forces:
        mean = sum(forces) / len(forces)
        return ("Here is my estimate.\n```json\n" + json.dumps(
            {"force_n": round(mean, 6), "reasoning": f"the mean F* of the {len(forces)} examples"}) + "\n```")
    return description_of(images[-1] if images else b"")


class _Handler(BaseHTTPRequestHandler):
    server: _Server

    def log_message(self, format: str, *args: Any) -> None:  # quiet
        pass

    def _send(self, status: int, data: dict[str, Any]) -> None:
        payload = json.dumps(data).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(payload)))
        try:
            self.end_headers()
            self.wfile.write(payload)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up first (the timeout test's slow answer): nothing is left to tell it

    def _error(self, status: int, message: str, code: str) -> None:
        self._send(status, {"error": {"message": message, "type": "invalid_request_error", "code": code}})

    def do_POST(self) -> None:  # noqa: N802 (the stdlib's name)
        raw = self.rfile.read(int(self.headers.get("Content-Length", "0")))
        body = json.loads(raw or b"{}")
        fake = self.server.fake
        fake.requests.append({"path": self.path, "body": body, "auth": self.headers.get("Authorization")})
        model = body.get("model")
        if self.headers.get("Authorization") == "Bearer refused":
            return self._error(401, "Incorrect API key provided: refused.", "invalid_api_key")
        if model == "missing":
            return self._error(404, "The model `missing` does not exist.", "model_not_found")
        if model == "slow":
            time.sleep(SLOW_S)
        digest = hashlib.sha256(raw).hexdigest()
        if model == "flaky" and digest not in fake.seen:
            fake.seen.add(digest)
            return self._error(503, "busy, try again", "overloaded")
        if self.path == "/v1/chat/completions":
            if model == "text-only" and _parts(body)[1]:
                return self._error(400, "text-only is not a multimodal model: image input is not supported",
                                   "invalid_request")
            return self._send(200, {
                "id": "chatcmpl-test", "object": "chat.completion", "created": 0, "model": model,
                "choices": [{"index": 0, "message": {"role": "assistant", "content": _chat_answer(body)},
                             "finish_reason": "stop"}],
                "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}})
        if self.path == "/v1/embeddings":
            texts = body["input"] if isinstance(body["input"], list) else [body["input"]]
            data = []
            for index, text in enumerate(texts):
                vector = embedding_of(text)
                encoded: Any = vector if body.get("encoding_format") != "base64" else base64.b64encode(
                    struct.pack(f"<{len(vector)}f", *vector)).decode()
                data.append({"object": "embedding", "index": index, "embedding": encoded})
            return self._send(200, {"object": "list", "data": data, "model": model,
                                    "usage": {"prompt_tokens": 1, "total_tokens": 1}})
        return self._error(404, f"no route {self.path}", "not_found")


class _Server(ThreadingHTTPServer):
    fake: FakeVlm
    daemon_threads = True


@pytest.fixture
def fake_vlm() -> Iterator[FakeVlm]:
    """The local server, on a free port of 127.0.0.1 in a thread, for one test."""
    server = _Server(("127.0.0.1", 0), _Handler)
    server.fake = FakeVlm(url=f"http://127.0.0.1:{server.server_address[1]}/v1")
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield server.fake
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


@pytest.fixture
def dead_url() -> str:
    """A base URL where nothing listens (a port of 127.0.0.1 that was free a moment ago)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"
