"""One way to declare and check every settings table and pool record: frozen pydantic models.

Why pydantic (v2) and not hand-written checks: it is the field's standard for typed, validated data, its checks run
in compiled code (cheap even for a 10,000-session pool), and its error reports carry the path of the bad field, so
every bad value, whatever the model, becomes the same one line::

    rig file bench.toml [gripper]: baud = -5: must be greater than 0

A model declares its fields with types, defaults and constraints (``Field(gt=0)``), and cross-field rules in a
``model_validator``; :func:`validate_model` turns a mapping into the model or raises the caller's error type
(:class:`ConfigurationError` for settings, :class:`PoolError` for records read from disk) with that one line.

The models are strict: a bool is not a number, a float is not an integer, a string is not a number, NaN and
infinity are refused, and an unknown key is an error naming the known ones. An integer is accepted where a float
is wanted (TOML writes ``10`` for ten newtons).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar, cast

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError
from pydantic._internal._model_construction import ModelMetaclass  # BaseModel's metaclass, which pydantic exports

from forcepool.protocols.errors import ConfigurationError, ForcepoolError

__all__ = ["FrozenModel", "ListAsTuple", "SettingsModel", "describe_validation_error", "in_range", "validate_model"]

ModelT = TypeVar("ModelT", bound="FrozenModel")


class FrozenModel(BaseModel):
    """Base of every settings and record model: immutable, strict, no unknown keys, finite numbers only."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False,
                              validate_default=False, arbitrary_types_allowed=False)

    @classmethod
    def known_keys(cls) -> list[str]:
        """Every field's name, in declaration order."""
        return list(cls.model_fields)


def _field_path(location: tuple[int | str, ...]) -> str:
    path = ""
    for part in location:
        if part == "[key]":  # pydantic's marker of a bad dict key: the key itself is already the part before
            continue
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            path += f".{part}" if path else str(part)
    return path


def _reason(error: Mapping[str, Any]) -> str:
    """Pydantic's message, in the CLI's voice: lower case, no trailing full stop."""
    message = str(error["msg"])
    message = message.removeprefix("Value error, ").removeprefix("Assertion failed, ")
    message = message.replace("Input should be", "must be")
    return message[:1].lower() + message[1:].rstrip(".")


def describe_validation_error(error: ValidationError, where: str, known_keys: list[str] | None = None,
                              noun: str = "setting") -> str:
    """The one line a bad value gives: ``<where>: <field> = <value>: <reason>`` for the first problem found.
    ``noun`` is what a key is called in the message ("setting" in a rig file, "field" in a record)."""
    problems = error.errors(include_url=False)
    first = problems[0]
    field = _field_path(tuple(first["loc"]))
    kind = first["type"]
    if kind == "missing":
        line = f"{where}: the {noun} {field!r} is required"
    elif kind == "extra_forbidden":
        known = f"; known: {', '.join(known_keys)}" if known_keys else ""
        line = f"{where}: unknown {noun} {field!r}{known}"
    elif field:
        line = f"{where}: {field} = {first['input']!r}: {_reason(first)}"
    else:
        line = f"{where}: {_reason(first)}"
    if len(problems) > 1:
        line += f" (and {len(problems) - 1} more)"
    return line


def validate_model(model: type[ModelT], values: Mapping[str, Any], where: str,
                   error: type[ForcepoolError] = ConfigurationError, noun: str = "setting") -> ModelT:
    """``model`` built from ``values``; a bad or unknown value raises ``error`` with one line naming ``where``
    (a file and table, such as ``rig file bench.toml [gripper]``) and the field."""
    if not isinstance(values, Mapping):
        raise error(f"{where}: must be a table of {noun}s, got {type(values).__name__}")
    try:
        return model.model_validate(dict(values))
    except ValidationError as exc:
        raise error(describe_validation_error(exc, where, model.known_keys(), noun), hint=_hint(exc)) from None


def _hint(error: ValidationError) -> str | None:
    """The hint of a ForcepoolError a model validator raised (pydantic keeps the exception in the error's context)."""
    raised = error.errors(include_url=False)[0].get("ctx", {}).get("error")
    return getattr(raised, "hint", None)


#: For a tuple field that a TOML file gives as an array: the list becomes a tuple, its items still checked strictly.
ListAsTuple = BeforeValidator(lambda value: tuple(value) if isinstance(value, list) else value)


def in_range(default: Any, bounds: tuple[float, float, bool]) -> Any:
    """A ``Field`` with ``default`` that accepts values within ``bounds``: ``(low, high, whether low itself is
    allowed)``, high always allowed. For settings whose ranges are kept in one table beside the model."""
    low, high, low_included = bounds
    if low_included:
        return Field(default, ge=low, le=high)
    return Field(default, gt=low, le=high)


class _RaisesConfigurationError(ModelMetaclass):
    """Building a settings model directly (``SimSettings(time_step_s=0)``) raises ConfigurationError, not pydantic's
    ValidationError. On the metaclass, not in ``__init__``: pydantic would run a custom ``__init__`` inside
    ``model_validate`` and nested models too, and wrap its error in another."""

    def __call__(cls, *args: Any, **values: Any) -> Any:
        try:
            return super().__call__(*args, **values)
        except ValidationError as exc:
            model = cast("type[SettingsModel]", cls)
            raise ConfigurationError(describe_validation_error(exc, model.what, model.known_keys(), model.noun),
                                     hint=_hint(exc)) from None


class SettingsModel(FrozenModel, metaclass=_RaisesConfigurationError):
    """Base of every settings type: a :class:`FrozenModel` whose bad values raise :class:`ConfigurationError` with
    the one line, also when it is built directly in Python (then ``where`` is the class's ``what``, such as
    "LEGATO gripper"); :meth:`from_settings` takes the ``where`` of a file and table."""

    what: ClassVar[str] = "settings"
    #: What one key is called in an error ("setting"; "parameter" for the protocol's).
    noun: ClassVar[str] = "setting"

    @classmethod
    def from_settings(cls: type[ModelT], settings: Mapping[str, Any], where: str | None = None) -> ModelT:
        """The settings from a mapping (a rig file's table, a protocol file); a bad or unknown value is a
        ConfigurationError naming ``where`` (default: the class's ``what``) and the field."""
        return validate_model(cls, settings, where or str(getattr(cls, "what", cls.__name__)),
                              noun=str(getattr(cls, "noun", "setting")))

    def replace(self: ModelT, **changes: Any) -> ModelT:
        """A copy with some fields changed, checked like the original (unknown names and bad values are errors)."""
        values = {name: getattr(self, name) for name in type(self).model_fields}
        return type(self).from_settings({**values, **changes})  # type: ignore[attr-defined,no-any-return]
