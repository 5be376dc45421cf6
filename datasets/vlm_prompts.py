"""The Exp-Force prompts: a versioned TOML file the user may copy and edit, and the chat messages built from it.

The paper's structure: a task context shared by every request (the objective; the gripper's embodiment, its
geometry and materials, with an optional side-view image; an optional scale-reference image), then the step's
instruction, then the image(s). The built-in file is ``prompt_files/exp_force.toml`` beside this module; its
``version`` is recorded with every description a model writes and is part of the answer cache's key.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import Field

from forcepool.datasets.vlm_client import image_part, text_part
from forcepool.protocols.errors import ConfigurationError, DeviceError
from forcepool.protocols.validation import FrozenModel, validate_model

__all__ = ["BUILTIN_PROMPT", "Experience", "ForceAnswer", "Prompt", "load_prompt", "parse_force_answer"]

#: The prompt file shipped with forcepool.
BUILTIN_PROMPT = Path(__file__).resolve().parent / "prompt_files" / "exp_force.toml"


class _Context(FrozenModel):
    objective: str = Field(min_length=1)
    embodiment: str = Field(min_length=1)
    gripper_image: str | None = None
    scale_image: str | None = None


class _Instruction(FrozenModel):
    instruction: str = Field(min_length=1)


class _PromptFile(FrozenModel):
    version: str = Field(min_length=1)
    context: _Context
    describe: _Instruction
    predict: _Instruction


@dataclass(frozen=True)
class Experience:
    """One experience shown to the predictor: name, mass in g (None if unknown), description, image, F* in N."""

    object_id: str
    name: str
    mass_g: float | None
    description: str
    image: Path | None
    f_star_n: float


@dataclass(frozen=True)
class ForceAnswer:
    """The predictor's answer: the force in N and the model's reasoning (as it gave it)."""

    force_n: float
    reasoning: str


@dataclass(frozen=True)
class Prompt:
    """A loaded prompt file: its version, the text of each part, and the context's optional images."""

    version: str
    objective: str
    embodiment: str
    describe_instruction: str
    predict_instruction: str
    gripper_image: Path | None
    scale_image: Path | None
    source: Path

    def _context(self) -> list[dict[str, Any]]:
        parts = [text_part(f"Task: {self.objective}\n\nGripper: {self.embodiment}")]
        if self.gripper_image is not None:
            parts += [text_part("The gripper, seen from the side:"), image_part(self.gripper_image)]
        if self.scale_image is not None:
            parts += [text_part("An object of known size, for scale:"), image_part(self.scale_image)]
        return parts

    def describe_messages(self, image: Path) -> list[dict[str, Any]]:
        """The chat that asks for one object's grasp-relevant description from its pre-grasp image."""
        return [{"role": "user", "content": [*self._context(), text_part(self.describe_instruction),
                                             image_part(image)]}]

    def predict_messages(self, experiences: Sequence[Experience], query: Experience) -> list[dict[str, Any]]:
        """The chat that asks for the query's F* with the retrieved experiences as in-context examples (the
        query's f_star_n is not shown)."""
        parts = self._context()
        for number, experience in enumerate(experiences, start=1):
            parts.append(text_part(f"Example {number}: {_about(experience)}\nMeasured F* = "
                                   f"{experience.f_star_n:g} N"))
            if experience.image is not None:
                parts.append(image_part(experience.image))
        parts.append(text_part(self.predict_instruction))
        parts.append(text_part(f"New object: {_about(query)}"))
        if query.image is not None:
            parts.append(image_part(query.image))
        return [{"role": "user", "content": parts}]


def _about(experience: Experience) -> str:
    mass = "unknown" if experience.mass_g is None or not math.isfinite(experience.mass_g) else \
        f"{experience.mass_g:g} g"
    return f"{experience.name} (mass {mass}). {experience.description}".strip()


def load_prompt(path: Path | None = None) -> Prompt:
    """The prompt file at path (default: the built-in one); a missing part or unknown key is a ConfigurationError
    naming the file and the field. Image paths are relative to the file."""
    source = Path(path) if path is not None else BUILTIN_PROMPT
    try:
        data = tomllib.loads(source.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigurationError(f"{source}: cannot read the prompt file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"{source}: not valid TOML: {exc}") from None
    parsed = validate_model(_PromptFile, data, f"prompt file {source}")

    def image(name: str | None) -> Path | None:
        if name is None:
            return None
        resolved = (source.parent / name).resolve()
        if not resolved.is_file():
            raise ConfigurationError(f"prompt file {source}: image {name!r} does not exist ({resolved})")
        return resolved

    return Prompt(version=parsed.version, objective=parsed.context.objective.strip(),
                  embodiment=parsed.context.embodiment.strip(),
                  describe_instruction=parsed.describe.instruction.strip(),
                  predict_instruction=parsed.predict.instruction.strip(),
                  gripper_image=image(parsed.context.gripper_image), scale_image=image(parsed.context.scale_image),
                  source=source)


_JSON_OBJECT = re.compile(r"\{.*\}", re.S)
_NUMBER_N = re.compile(r"(-?\d+(?:\.\d+)?)\s*N\b")


def parse_force_answer(text: str, model: str) -> ForceAnswer:
    """The force and reasoning in a predictor's answer: the JSON object it was asked for (also inside a code
    fence or after some words), else the last "<number> N" it wrote. DeviceError when it gave no force."""
    force: Any = None
    reasoning = text.strip()
    match = _JSON_OBJECT.search(text)
    if match:
        try:
            data = json.loads(match.group(0))
        except ValueError:
            data = None
        if isinstance(data, dict):
            force = data.get("force_n")
            reasoning = str(data.get("reasoning", reasoning)).strip()
    if not isinstance(force, int | float) or isinstance(force, bool):
        numbers = _NUMBER_N.findall(text)
        force = float(numbers[-1]) if numbers else None
    if force is None or not math.isfinite(float(force)) or float(force) < 0:
        shown = text.strip().replace("\n", " ")[:120]
        raise DeviceError(f"the model {model!r} gave no grip force in its answer: {shown!r}")
    return ForceAnswer(force_n=float(force), reasoning=reasoning)
