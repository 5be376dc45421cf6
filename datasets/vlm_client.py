"""A vision-language model behind any OpenAI-compatible endpoint: a hosted API, or vLLM or Ollama serving an open
model on the lab's own machine. Used to describe objects from their pre-grasp images and to predict grasp forces.

The `openai` client does the talking (``pip install 'forcepool[vlm]'``); it is imported only when an endpoint is
opened, so nothing else of forcepool needs it. It is configured as that client is: ``OPENAI_BASE_URL`` and
``OPENAI_API_KEY`` unless given; its own timeout and retries with exponential backoff (``max_retries``) apply to
every request. Answers are cached on disk (:class:`AnswerCache`), keyed by everything the answer depends on (the
model, the prompt's version and text, the images' bytes), so a rerun costs nothing.

The failures a user meets are one clear error each: no endpoint there (DeviceError, as a device that cannot be
reached), the key refused, an unknown model, a model that takes no image input (ConfigurationError).
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from forcepool.protocols.errors import ConfigurationError, DeviceError, PoolError

if TYPE_CHECKING:
    import openai

__all__ = ["AnswerCache", "CACHE_DIR", "VlmEndpoint", "image_part", "text_part"]

#: The pool's cache of model answers, one JSON file per request.
CACHE_DIR = ".vlm-cache"
_INSTALL_HINT = "pip install 'forcepool[vlm]'"
_IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webp": "image/webp"}
#: How a server refuses images to a model that cannot read them: OpenAI ("image_url is only supported by certain
#: models"), vLLM ("... is not a multimodal model", "At most 0 image(s) may be provided"), Ollama and llama.cpp
#: ("does not support images", "image input is not supported").
_NO_IMAGE = re.compile(r"image\w*\W.*(?:only supported|not supported)|not a multi-?modal|at most 0 image"
                       r"|(?:not|n't) support\w* (?:image|vision)", re.I | re.S)


def text_part(text: str) -> dict[str, Any]:
    """A text part of a chat message."""
    return {"type": "text", "text": text}


def image_part(path: Path) -> dict[str, Any]:
    """An image part of a chat message: the file inlined as a base64 data URL (PNG, JPEG or WebP)."""
    path = Path(path)
    media_type = _IMAGE_TYPES.get(path.suffix.lower())
    if media_type is None:
        raise ConfigurationError(f"{path}: not an image the model can take ({', '.join(_IMAGE_TYPES)})")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigurationError(f"{path}: cannot read the image: {exc}") from None
    return {"type": "image_url", "image_url": {"url": f"data:{media_type};base64,{base64.b64encode(data).decode()}"}}


class AnswerCache:
    """Model answers on disk under the pool (``<pool>/.vlm-cache/<key>.json``), written atomically.

    The key is the SHA-256 of the whole request (kind, model, prompt version, messages with their images inlined,
    options), so a changed prompt, model or image is a new request, and the same one is answered from disk.
    """

    def __init__(self, directory: Path | None) -> None:
        self.directory = None if directory is None else Path(directory)
        self.hits = 0
        self.misses = 0

    @staticmethod
    def key(request: dict[str, Any]) -> str:
        """The cache key of a request (any JSON data)."""
        return hashlib.sha256(json.dumps(request, sort_keys=True, ensure_ascii=False).encode()).hexdigest()

    def get(self, key: str) -> Any:
        """The stored answer of key, or None."""
        if self.directory is None:
            return None
        path = self.directory / f"{key}.json"
        try:
            answer = json.loads(path.read_text(encoding="utf-8"))["answer"]
        except FileNotFoundError:
            self.misses += 1
            return None
        except (OSError, ValueError, KeyError, TypeError):  # a damaged entry is asked again, then replaced
            self.misses += 1
            return None
        self.hits += 1
        return answer

    def put(self, key: str, answer: Any, about: dict[str, Any]) -> None:
        """Store an answer (with a few words of what it answered, for a person reading the cache)."""
        if self.directory is None:
            return
        final = self.directory / f"{key}.json"
        tmp = self.directory / f".{key}.{secrets.token_hex(3)}.tmp"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps({**about, "answer": answer}, ensure_ascii=False, indent=2) + "\n",
                           encoding="utf-8")
            os.replace(tmp, final)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise PoolError(f"{self.directory}: cannot write the model answer cache: {exc}") from None


@dataclass(frozen=True)
class VlmEndpoint:
    """Where and how to ask a model: an OpenAI-compatible base URL (None: ``OPENAI_BASE_URL``, else OpenAI's),
    the API key (None: ``OPENAI_API_KEY``; a local server takes any), the model's name, the timeout of one request
    in s, and how many times a failed request is retried (with the client's exponential backoff)."""

    model: str
    base_url: str | None = None
    api_key: str | None = None
    timeout_s: float = 60.0
    max_retries: int = 2

    def where(self) -> str:
        """The endpoint's URL as the client resolves it, for messages."""
        return self.base_url or os.environ.get("OPENAI_BASE_URL") or "https://api.openai.com/v1"

    def client(self) -> openai.OpenAI:
        """An openai client for this endpoint (ConfigurationError naming the extra when openai is not installed)."""
        try:
            import openai
        except ImportError:
            raise ConfigurationError("asking a vision-language model needs the openai client, which is not "
                                     "installed", hint=_INSTALL_HINT) from None
        # A local server takes any key; the client refuses to start without one.
        api_key = self.api_key or os.environ.get("OPENAI_API_KEY") or "none"
        return openai.OpenAI(base_url=self.where(), api_key=api_key, timeout=self.timeout_s,
                             max_retries=self.max_retries)

    def _failure(self, exc: Exception) -> Exception:
        """The forcepool error of an openai failure."""
        import openai

        where = self.where()
        if isinstance(exc, openai.APITimeoutError):
            return DeviceError(f"the model endpoint {where} did not answer within {self.timeout_s:g} s "
                               f"({self.max_retries} retries)", hint="raise --timeout-s, or check the server's load")
        if isinstance(exc, openai.APIConnectionError):
            return DeviceError(f"no model endpoint at {where}: {exc}",
                               hint="start the server (vLLM, Ollama), or set --base-url / OPENAI_BASE_URL")
        if isinstance(exc, openai.AuthenticationError | openai.PermissionDeniedError):
            return ConfigurationError(f"the model endpoint {where} refused the API key ({exc.status_code})",
                                      hint="set --api-key or OPENAI_API_KEY")
        if isinstance(exc, openai.NotFoundError):
            return ConfigurationError(f"the model endpoint {where} has no model {self.model!r}: {exc.message}")
        if isinstance(exc, openai.BadRequestError) and _NO_IMAGE.search(exc.message):
            return ConfigurationError(f"the model {self.model!r} at {where} does not take image input: "
                                      f"{exc.message}", hint="choose a vision-language model (--model)")
        if isinstance(exc, openai.APIStatusError):
            return DeviceError(f"the model endpoint {where} answered {exc.status_code}: {exc.message}")
        return DeviceError(f"the model endpoint {where} failed: {exc}")

    def chat(self, messages: list[dict[str, Any]], cache: AnswerCache, *, prompt_version: str | None = None,
             max_tokens: int = 512, client: openai.OpenAI | None = None) -> str:
        """The model's answer to a chat (temperature 0), from the cache when this exact request was asked before
        with the same prompt version (a new version is asked afresh even where its text is unchanged)."""
        request = {"kind": "chat", "model": self.model, "prompt_version": prompt_version, "messages": messages,
                   "max_tokens": max_tokens}
        key = cache.key(request)
        answer = cache.get(key)
        if isinstance(answer, str):
            return answer
        import openai

        try:
            response = (client or self.client()).chat.completions.create(
                model=self.model, messages=messages, temperature=0.0, max_tokens=max_tokens)  # type: ignore[arg-type]
        except openai.OpenAIError as exc:
            raise self._failure(exc) from None
        text = response.choices[0].message.content if response.choices else None
        if not text or not text.strip():
            raise DeviceError(f"the model {self.model!r} at {self.where()} gave an empty answer")
        cache.put(key, text, {"kind": "chat", "model": self.model, "prompt_version": prompt_version})
        return text

    def embed(self, texts: Sequence[str], cache: AnswerCache, *, client: openai.OpenAI | None = None) -> np.ndarray:
        """Unit-length embeddings of texts (one row each) from the endpoint's embeddings API, each text cached."""
        import openai

        keys = [cache.key({"kind": "embedding", "model": self.model, "text": t}) for t in texts]
        vectors: list[Any] = [cache.get(k) for k in keys]
        todo = [i for i, v in enumerate(vectors) if not isinstance(v, list)]
        if todo:
            try:
                response = (client or self.client()).embeddings.create(model=self.model,
                                                                       input=[texts[i] for i in todo])
            except openai.OpenAIError as exc:
                raise self._failure(exc) from None
            if len(response.data) != len(todo):
                raise DeviceError(f"the embeddings endpoint {self.where()} gave {len(response.data)} vectors for "
                                  f"{len(todo)} texts")
            for i, item in zip(todo, sorted(response.data, key=lambda d: d.index), strict=True):
                vectors[i] = [float(x) for x in item.embedding]
                cache.put(keys[i], vectors[i], {"kind": "embedding", "model": self.model})
        matrix = np.asarray(vectors, dtype=float).reshape(len(texts), -1)
        norms = np.linalg.norm(matrix, axis=1, keepdims=True)
        unit: np.ndarray = np.divide(matrix, norms, out=np.zeros_like(matrix), where=norms > 0)
        return unit
