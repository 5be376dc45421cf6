"""The measurement protocol's parameters, with the Exp-Force paper's values as defaults."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import Field, field_validator, model_validator

from forcepool.drivers.registry import DEFAULT_FORCE_LIMIT_N
from forcepool.protocols.errors import ConfigurationError
from forcepool.protocols.validation import SettingsModel, in_range

# 2: the close settles at the start force (force-holding), and labels are verified by fixed-force lifts.
PROTOCOL_VERSION = "2"


def _default_timeouts_s() -> dict[str, float]:
    # Generous bounds on every state: a state that lasts longer than this means a stuck device or a bug, never a
    # slow but healthy step. The lift's bound follows from its length and speed (see ProtocolParams.timeout_s).
    return {
        "opening": 10.0,
        "zeroing": 5.0,
        "capturing": 10.0,
        "approaching": 15.0,
        "closing": 60.0,
        "settling": 30.0,
        "lowering": 30.0,
        "releasing": 10.0,
    }


#: The physical range of each numeric protocol parameter: (low, high, whether low itself is allowed). Checked before
#: any device moves, so that no file can send the arm metres up, make a bound infinite or a label absurd.
PARAMETER_RANGES: dict[str, tuple[float, float, bool]] = {
    "start_force_n": (0.0, 50.0, False),
    "lift_height_mm": (0.0, 300.0, False),
    "lift_speed_mm_s": (0.1, 100.0, True),
    "tighten_step_mm": (0.0, 20.0, False),
    "round_step_n": (0.01, 5.0, True),
    "force_limit_n": (0.0, 200.0, False),
    "approach_speed_mm_s": (0.1, 200.0, True),
    "approach_margin_mm": (0.0, 100.0, True),
    "close_speed_mm_s": (0.1, 100.0, True),
    "contact_force_n": (0.0, 5.0, False),
    "force_confirm_s": (0.0, 1.0, True),
    "contact_search_mm": (0.0, 200.0, False),
    "slip_refractory_s": (0.0, 5.0, True),
    "settle_time_s": (0.0, 60.0, True),
    "drop_force_fraction": (0.0, 1.0, True),
    "drop_confirm_s": (0.0, 5.0, True),
    "force_limit_margin_n": (0.0, 10.0, True),
    "min_clear_lift_mm": (0.0, 100.0, True),
    "max_extra_lift_mm": (0.0, 300.0, True),
    "lower_speed_mm_s": (0.1, 200.0, True),
    "set_down_speed_mm_s": (0.1, 50.0, True),
    "set_down_margin_mm": (0.0, 100.0, True),
    "gap_tolerance_mm": (0.0, 20.0, False),
    "height_tolerance_mm": (0.0, 20.0, False),
    "zero_duration_s": (0.0, 10.0, True),
    "hold_gain_mm_per_n_s": (0.0, 200.0, False),
    "hold_max_speed_mm_s": (0.0, 200.0, False),
    "hold_settle_s": (0.0, 10.0, False),
    "hold_sample_tolerance_n": (0.0, 5.0, False),
    "hold_mean_tolerance_n": (0.0, 1.0, False),
    "verify_hold_s": (0.0, 120.0, False),
    "lift_ramp_s": (0.0, 10.0, True),
}
MAX_TRIALS = 100
MAX_TIMEOUT_S = 600.0

#: The longest a state may last, in s, as a protocol file's ``[timeouts_s]`` sets it.
TimeoutS = Annotated[float, Field(gt=0, le=MAX_TIMEOUT_S)]


def _ranged(name: str, default: float) -> Any:
    """The field of parameter ``name``: its default, and its range from PARAMETER_RANGES (the one place they live)."""
    return in_range(default, PARAMETER_RANGES[name])


class ForceHoldSettings(SettingsModel):
    """The knobs of the force-holding controller. Forces in N, speeds in mm/s, times in s.

    The commanded gap moves at ``gain_mm_per_n_s`` mm/s per newton of force error, at most ``max_speed_mm_s``;
    below ``contact_force_n`` (no contact yet) it closes at ``search_speed_mm_s``. The force has settled once every
    sample of the last ``settle_s`` lay within ``sample_tolerance_n`` of the target and their mean within
    ``mean_tolerance_n``.
    """

    what: ClassVar[str] = "force-holding controller"

    gain_mm_per_n_s: float = Field(gt=0)
    max_speed_mm_s: float = Field(gt=0)
    search_speed_mm_s: float = Field(gt=0)
    contact_force_n: float = Field(gt=0)
    sample_tolerance_n: float = Field(gt=0)
    mean_tolerance_n: float = Field(gt=0)
    settle_s: float = Field(gt=0)


class ProtocolParams(SettingsModel):
    """Every knob of the measurement protocol. Forces in N, distances in mm, speeds in mm/s, times in s.

    The numbers are checked against PARAMETER_RANGES; ``timeouts_s`` bounds states (those of the defaults) in
    (0, MAX_TIMEOUT_S] s; the start force must be below the force limit.
    """

    what: ClassVar[str] = "protocol parameters"
    noun: ClassVar[str] = "parameter"

    start_force_n: float = _ranged("start_force_n", 0.25)
    lift_height_mm: float = _ranged("lift_height_mm", 50.0)
    lift_speed_mm_s: float = _ranged("lift_speed_mm_s", 5.0)
    tighten_step_mm: float = _ranged("tighten_step_mm", 2.0)
    trials: int = Field(3, ge=1, le=MAX_TRIALS)
    aggregate: Literal["median", "mean", "max"] = "median"
    round_step_n: float = _ranged("round_step_n", 0.25)
    force_limit_n: float = _ranged("force_limit_n", DEFAULT_FORCE_LIMIT_N)

    # Closing: fast to the object's width plus this margin (when the width is known), then slowly until the
    # start force is reached. contact_force_n separates touching from sensor noise.
    approach_speed_mm_s: float = _ranged("approach_speed_mm_s", 50.0)
    approach_margin_mm: float = _ranged("approach_margin_mm", 6.0)
    close_speed_mm_s: float = _ranged("close_speed_mm_s", 4.0)
    contact_force_n: float = _ranged("contact_force_n", 0.05)
    # Contact and the start force count only once they hold this long, so one noisy sample does not stop the close.
    force_confirm_s: float = _ranged("force_confirm_s", 0.006)
    # With the object's width known, fingers that close this far inside it without reaching the start force have
    # found no object (the measured gap, unlike the commanded one, stops at the object's surface).
    contact_search_mm: float = _ranged("contact_search_mm", 15.0)
    # A slip within this window after a tightening is the same slip, not a new one. The tightening itself takes
    # about 20 ms and the slip flag clears 20-80 ms after the slip stops (sim window, FORTE band power). 0.2 s was
    # too slow for heavy round objects: a sphere needing 4 N (16 tightenings) was still slipping when the 30 mm pads
    # had risen 14.5 mm past its equator, and dropped.
    slip_refractory_s: float = _ranged("slip_refractory_s", 0.1)
    # After the lift, no slip for this long before the trial force is taken (the mean over this window).
    settle_time_s: float = _ranged("settle_time_s", 0.5)
    # Force lost during the lift: the grasp force stays below this fraction of the start force for drop_confirm_s.
    drop_force_fraction: float = _ranged("drop_force_fraction", 0.4)
    drop_confirm_s: float = _ranged("drop_confirm_s", 0.05)
    # A slip seen with less than this headroom to the force limit cannot be answered by another tightening.
    force_limit_margin_n: float = _ranged("force_limit_margin_n", 0.25)
    # The lift ends only once the arm has risen this far since the last slip, so that the object is off the table
    # before its force is taken (a grip that still slips when the arm stops would otherwise look like a hold). When
    # the planned lift is over too soon, it goes on, by up to max_extra_lift_mm.
    min_clear_lift_mm: float = _ranged("min_clear_lift_mm", 5.0)
    max_extra_lift_mm: float = _ranged("max_extra_lift_mm", 50.0)
    lower_speed_mm_s: float = _ranged("lower_speed_mm_s", 40.0)
    # Lowering is fast only down to set_down_margin_mm above where the object will touch the table (where it last
    # slipped on the way up, else the grasp pose), then at set_down_speed_mm_s: set down at 40 mm/s, a heavy
    # object's impact drove the measured grasp force 1.3 N past a 10 N limit (a pad's inertia on top of its capped
    # spring); at 5 mm/s it stays below.
    set_down_speed_mm_s: float = _ranged("set_down_speed_mm_s", 5.0)
    set_down_margin_mm: float = _ranged("set_down_margin_mm", 10.0)
    gap_tolerance_mm: float = _ranged("gap_tolerance_mm", 1.0)
    height_tolerance_mm: float = _ranged("height_tolerance_mm", 0.5)
    zero_duration_s: float = _ranged("zero_duration_s", 0.1)

    # The force-holding controller (forcepool.collector.grip.ForceHold) that settles the close at the start force
    # and holds a fixed-force lift at its target: the gap moves at hold_gain_mm_per_n_s per newton of force error,
    # at most hold_max_speed_mm_s, and the force has settled once every sample of the last hold_settle_s lay within
    # hold_sample_tolerance_n of the target and their mean within hold_mean_tolerance_n.
    hold_gain_mm_per_n_s: float = _ranged("hold_gain_mm_per_n_s", 20.0)
    hold_max_speed_mm_s: float = _ranged("hold_max_speed_mm_s", 20.0)
    hold_settle_s: float = _ranged("hold_settle_s", 0.3)
    hold_sample_tolerance_n: float = _ranged("hold_sample_tolerance_n", 0.06)
    hold_mean_tolerance_n: float = _ranged("hold_mean_tolerance_n", 0.005)

    # Verification: after the trials, fixed-force lifts confirm that the label held and the level below it did not
    # (see forcepool.collector.verification). Each lift holds verify_hold_s at the top. A fixed-force lift ramps its
    # speed up over lift_ramp_s, so that the object's inertia does not add to its weight as the lift starts (1 % of
    # g at a 100 mm/s^2 start would make a level 1 % above the need slip).
    verify: bool = True
    verify_hold_s: float = _ranged("verify_hold_s", 1.0)
    lift_ramp_s: float = _ranged("lift_ramp_s", 1.0)
    timeouts_s: dict[str, TimeoutS] = Field(default_factory=_default_timeouts_s)

    @field_validator("timeouts_s")
    @classmethod
    def _known_states(cls, timeouts_s: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(timeouts_s) - set(_default_timeouts_s()))
        if unknown:
            raise ValueError(f"unknown protocol state {unknown[0]!r}; states: {', '.join(_default_timeouts_s())}")
        return timeouts_s

    @model_validator(mode="after")
    def _start_below_limit(self) -> ProtocolParams:
        if self.start_force_n >= self.force_limit_n:
            raise ValueError(f"start_force_n = {self.start_force_n}: must be below force_limit_n "
                             f"({self.force_limit_n} N)")
        return self

    def timeout_s(self, state: str) -> float:
        """The longest a state may last before the trial ends as a timeout."""
        if state == "lifting":
            return 2.0 * (self.lift_height_mm + self.max_extra_lift_mm) / self.lift_speed_mm_s + 10.0
        return {**_default_timeouts_s(), **self.timeouts_s}.get(state, math.inf)

    @property
    def max_target_force_n(self) -> float:
        """The highest force a fixed-force lift may hold: the force limit less its margin (the gripper caps the
        force at the limit, so a target there could never settle)."""
        return round(self.force_limit_n - self.force_limit_margin_n, 6)

    def force_hold(self, search_speed_mm_s: float, max_speed_mm_s: float | None = None) -> ForceHoldSettings:
        """The force-holding controller's settings, closing at search_speed_mm_s before contact."""
        return ForceHoldSettings(
            gain_mm_per_n_s=self.hold_gain_mm_per_n_s,
            max_speed_mm_s=self.hold_max_speed_mm_s if max_speed_mm_s is None else max_speed_mm_s,
            search_speed_mm_s=search_speed_mm_s,
            contact_force_n=self.contact_force_n,
            sample_tolerance_n=self.hold_sample_tolerance_n,
            mean_tolerance_n=self.hold_mean_tolerance_n,
            settle_s=self.hold_settle_s,
        )

    def with_overrides(self, **overrides: Any) -> ProtocolParams:
        """A copy with some parameters changed, checked like the original (see :meth:`replace`)."""
        return self.replace(**overrides)

    @classmethod
    def from_toml(cls, path: Path) -> ProtocolParams:
        """The defaults with the parameters a TOML file sets (top-level keys named as the fields here); a bad one
        is a ConfigurationError naming the file and the parameter."""
        try:
            with Path(path).open("rb") as stream:
                table = tomllib.load(stream)
        except OSError as error:
            raise ConfigurationError(f"{path}: cannot read the protocol file: {error}") from None
        except tomllib.TOMLDecodeError as error:
            raise ConfigurationError(f"{path}: not valid TOML: {error}") from None
        return cls.from_settings(table, f"protocol file {path}")

    def as_record(self) -> dict[str, Any]:
        """The parameters as plain data for session records and log metadata, with the protocol version."""
        return {"version": PROTOCOL_VERSION, **self.model_dump()}


def ceil_to_step(force_n: float, step_n: float) -> float:
    """Round a force up to the next multiple of step_n (a value already on the grid stays)."""
    steps = math.ceil(round(force_n / step_n, 9))
    return round(max(steps, 1) * step_n, 6)
