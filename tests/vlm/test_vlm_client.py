"""The vision-language model client against a real local server: the paper's prompt structure, the answer cache, the
retries, the embeddings, and one clear error for each way an endpoint fails."""

from __future__ import annotations

import builtins
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from forcepool.datasets.vlm_client import AnswerCache, VlmEndpoint
from forcepool.datasets.vlm_prompts import BUILTIN_PROMPT, Experience, load_prompt, parse_force_answer
from forcepool.protocols.errors import ConfigurationError, DeviceError


def image(path: Path, value: int) -> Path:
    assert cv2.imwrite(str(path), np.full((12, 16, 3), value, np.uint8))
    return path


def test_a_description_is_asked_once_then_answered_from_the_cache(fake_vlm: Any, tmp_path: Path) -> None:
    endpoint = VlmEndpoint(model="vlm", base_url=fake_vlm.url, api_key="key")
    prompt = load_prompt()
    egg = image(tmp_path / "egg.png", 200)
    cache = AnswerCache(tmp_path / "cache")
    first = endpoint.chat(prompt.describe_messages(egg), cache)
    assert first == fake_vlm.description_of(egg.read_bytes())
    assert endpoint.chat(prompt.describe_messages(egg), AnswerCache(tmp_path / "cache")) == first
    assert fake_vlm.count("/v1/chat/completions") == 1  # the rerun cost nothing
    # The paper's structure: the shared context (objective, embodiment), the instruction, then the image.
    [message] = fake_vlm.requests[0]["body"]["messages"]
    kinds = [part["type"] for part in message["content"]]
    assert kinds == ["text", "text", "image_url"]
    assert prompt.objective in message["content"][0]["text"] and prompt.embodiment in message["content"][0]["text"]
    assert message["content"][1]["text"] == prompt.describe_instruction
    assert fake_vlm.requests[0]["auth"] == "Bearer key"
    # Another image, or another model, is a new request.
    endpoint.chat(prompt.describe_messages(image(tmp_path / "cup.png", 10)), cache)
    VlmEndpoint(model="other", base_url=fake_vlm.url).chat(prompt.describe_messages(egg), cache)
    assert fake_vlm.count("/v1/chat/completions") == 3


def test_the_prompt_file_is_versioned_and_may_carry_the_gripper_and_scale_images(tmp_path: Path) -> None:
    builtin = load_prompt()
    assert builtin.version == "exp-force-1" and builtin.source == BUILTIN_PROMPT
    mine = tmp_path / "mine.toml"
    image(tmp_path / "side.png", 1)
    image(tmp_path / "ruler.png", 2)
    text = BUILTIN_PROMPT.read_text(encoding="utf-8").replace('version = "exp-force-1"', 'version = "lab-2"')
    text = text.replace('# gripper_image = "gripper-side.png"', 'gripper_image = "side.png"')
    text = text.replace('# scale_image = "scale-reference.png"', 'scale_image = "ruler.png"')
    mine.write_text(text, encoding="utf-8")
    prompt = load_prompt(mine)
    assert prompt.version == "lab-2" and prompt.gripper_image == (tmp_path / "side.png").resolve()
    content = prompt.describe_messages(image(tmp_path / "egg.png", 3))[0]["content"]
    assert [p["type"] for p in content] == ["text", "text", "image_url", "text", "image_url", "text", "image_url"]
    mine.write_text(text.replace('scale_image = "ruler.png"', 'scale_image = "nothing.png"'), encoding="utf-8")
    with pytest.raises(ConfigurationError, match="image 'nothing.png' does not exist"):
        load_prompt(mine)
    mine.write_text('version = "x"\n[context]\nobjective = "o"\nembodiment = "e"\n[describe]\ninstruction = "d"\n',
                    encoding="utf-8")
    with pytest.raises(ConfigurationError, match=f"prompt file {mine}: .*predict"):
        load_prompt(mine)


def test_the_predict_request_shows_the_experiences_and_not_the_querys_force(fake_vlm: Any, tmp_path: Path) -> None:
    prompt = load_prompt()
    experiences = [Experience(f"o{i}", f"thing {i}", 10.0 * i, f"a thing {i}", image(tmp_path / f"{i}.png", i),
                              0.25 * i) for i in range(1, 4)]
    query = Experience("q", "new thing", 25.0, "a new thing", image(tmp_path / "q.png", 99), 123.0)
    messages = prompt.predict_messages(experiences, query)
    text = " ".join(p["text"] for p in messages[0]["content"] if p["type"] == "text")
    assert "Measured F* = 0.25 N" in text and "Measured F* = 0.75 N" in text and "123" not in text
    assert "new thing (mass 25 g)" in text
    answer = VlmEndpoint(model="vlm", base_url=fake_vlm.url).chat(messages, AnswerCache(None))
    parsed = parse_force_answer(answer, "vlm")
    assert parsed.force_n == pytest.approx(0.5) and parsed.reasoning == "the mean F* of the 3 examples"


@pytest.mark.parametrize(("text", "force_n"), [
    ('{"force_n": 1.75, "reasoning": "like the egg"}', 1.75),
    ('I think\n```json\n{"force_n": 2, "reasoning": "r"}\n```', 2.0),
    ("About 1.5 N should hold it, maybe 2.25 N to be safe.", 2.25),
])
def test_parse_force_answer(text: str, force_n: float) -> None:
    assert parse_force_answer(text, "m").force_n == force_n


def test_an_answer_without_a_force_is_a_clear_error() -> None:
    with pytest.raises(DeviceError, match="the model 'm' gave no grip force in its answer: 'I cannot tell'"):
        parse_force_answer("I cannot tell", "m")


def test_embeddings_are_unit_vectors_and_cached(fake_vlm: Any, tmp_path: Path) -> None:
    endpoint = VlmEndpoint(model="embed", base_url=fake_vlm.url)
    cache = AnswerCache(tmp_path / "cache")
    vectors = endpoint.embed(["a glass jar", "a rubber ball"], cache)
    expected = np.asarray([fake_vlm.embedding_of("a glass jar"), fake_vlm.embedding_of("a rubber ball")])
    assert np.allclose(vectors, expected / np.linalg.norm(expected, axis=1, keepdims=True), atol=1e-6)
    again = endpoint.embed(["a rubber ball", "a paper cup"], cache)  # one text known, one new
    assert np.allclose(again[0], vectors[1])
    assert fake_vlm.count("/v1/embeddings") == 2
    assert fake_vlm.requests[-1]["body"]["input"] == ["a paper cup"]


def test_a_busy_server_is_retried_by_the_client(fake_vlm: Any, tmp_path: Path) -> None:
    endpoint = VlmEndpoint(model="flaky", base_url=fake_vlm.url, max_retries=2)
    answer = endpoint.chat(load_prompt().describe_messages(image(tmp_path / "e.png", 5)), AnswerCache(None))
    assert answer.startswith("A test object")
    assert fake_vlm.count("/v1/chat/completions") == 2  # a 503, then the retry
    no_retries = VlmEndpoint(model="flaky", base_url=fake_vlm.url, max_retries=0)
    with pytest.raises(DeviceError, match="answered 503"):
        no_retries.chat(load_prompt().describe_messages(image(tmp_path / "f.png", 6)), AnswerCache(None))


@pytest.mark.parametrize(("model", "key", "error", "message"), [
    ("vlm", "refused", ConfigurationError, "refused the API key \\(401\\)"),
    ("missing", "key", ConfigurationError, "has no model 'missing'"),
    ("text-only", "key", ConfigurationError, "the model 'text-only' at .* does not take image input"),
])
def test_each_failure_is_one_clear_error(fake_vlm: Any, tmp_path: Path, model: str, key: str,
                                         error: type[Exception], message: str) -> None:
    endpoint = VlmEndpoint(model=model, base_url=fake_vlm.url, api_key=key, max_retries=0)
    with pytest.raises(error, match=message):
        endpoint.chat(load_prompt().describe_messages(image(tmp_path / "e.png", 5)), AnswerCache(tmp_path / "c"))
    assert not (tmp_path / "c").exists()  # a failure is not cached


def test_a_server_slower_than_the_timeout_is_a_device_error(fake_vlm: Any, tmp_path: Path) -> None:
    endpoint = VlmEndpoint(model="slow", base_url=fake_vlm.url, max_retries=0, timeout_s=0.3)
    with pytest.raises(DeviceError, match=r"did not answer within 0.3 s \(0 retries\)") as info:
        endpoint.chat(load_prompt().describe_messages(image(tmp_path / "e.png", 5)), AnswerCache(None))
    assert "--timeout-s" in (info.value.hint or "")


@pytest.mark.parametrize(("message", "no_image"), [
    ("Invalid content type. image_url is only supported by certain models.", True),  # OpenAI
    ("Qwen/Qwen2.5-7B-Instruct is not a multimodal model", True),  # vLLM
    ("At most 0 image(s) may be provided in one request.", True),  # vLLM
    ("image input is not supported - hint: you may need to provide the mmproj", True),  # llama.cpp
    ("the model does not support images", True),
    ("the image is too large: 30 MB", False),
    ("max_tokens must be at least 1", False),
])
def test_which_refusals_mean_no_image_input(message: str, no_image: bool) -> None:
    from forcepool.datasets.vlm_client import _NO_IMAGE

    assert bool(_NO_IMAGE.search(message)) is no_image


def test_no_endpoint_is_a_device_error_with_a_hint(dead_url: str, tmp_path: Path) -> None:
    endpoint = VlmEndpoint(model="vlm", base_url=dead_url, max_retries=0, timeout_s=5)
    with pytest.raises(DeviceError, match=f"no model endpoint at {dead_url}") as info:
        endpoint.chat(load_prompt().describe_messages(image(tmp_path / "e.png", 5)), AnswerCache(None))
    assert "OPENAI_BASE_URL" in (info.value.hint or "")


def test_the_base_url_and_key_come_from_the_environment_as_the_openai_client_reads_them(
        fake_vlm: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_BASE_URL", fake_vlm.url)
    monkeypatch.setenv("OPENAI_API_KEY", "from-env")
    VlmEndpoint(model="vlm").chat(load_prompt().describe_messages(image(tmp_path / "e.png", 5)), AnswerCache(None))
    assert fake_vlm.requests[-1]["auth"] == "Bearer from-env"


def test_without_openai_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def no_openai(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "openai":
            raise ImportError("No module named 'openai'")  # as on a machine without the extra
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_openai)
    with pytest.raises(ConfigurationError, match="needs the openai client") as info:
        VlmEndpoint(model="vlm").client()
    assert info.value.hint == "pip install 'forcepool[vlm]'"
