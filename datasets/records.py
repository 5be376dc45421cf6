"""The records of the pool, defined once: every reader and writer of the pool builds or reads these models.

Each file the pool keeps has one frozen model (:class:`~forcepool.protocols.validation.FrozenModel`, pydantic v2):

- :class:`Session`: a session's ``session.json`` (less the two keys the pool itself sets, ``format_version`` and
  ``session_id``), with its :class:`Trial` list, an automatic session's :class:`Verification` (its
  :class:`VerificationLift` list), a teleoperated session's :class:`TeleopRecord` (its :class:`TeleopEvidence`) and
  an imported session's :class:`ImportOrigin`;
- :class:`GraspCheckRecord`: a grasp check's ``check.json`` (forcepool.datasets.grasp_checks);
- :class:`DescriptionBatch`: a description batch file with its :class:`DescriptionItem` list
  (forcepool.datasets.descriptions).

The on-disk JSON is the models' fields in declaration order, leaving out the optional fields a writer did not set
(``model_dump(exclude_unset=True)``): an automatic, a teleoperated and an imported session each write the keys they
always wrote, in the same order, and a file read back keeps exactly the keys it had. Paths in a record are strings
relative to the record's directory (the pool makes them relative on commit).

:data:`FORMAT_VERSION` is the version of these files this code writes and the newest it reads.
"""

from __future__ import annotations

import json
from datetime import datetime, timedelta
from enum import StrEnum
from pathlib import Path, PurePath
from typing import Annotated, Any, Self

from pydantic import AfterValidator, BeforeValidator, Field, PrivateAttr, field_validator, model_validator

from forcepool.datasets._json import json_default
from forcepool.datasets.catalog import MAX_FORCE_N, MAX_MASS_G
from forcepool.protocols.errors import PoolError
from forcepool.protocols.validation import FrozenModel, validate_model

__all__ = [
    "AUTO_SOURCE",
    "FORMAT_VERSION",
    "IMPORTED_SOURCE",
    "TELEOP_SOURCE",
    "DescriptionBatch",
    "DescriptionItem",
    "GraspCheckRecord",
    "ImportOrigin",
    "PoolRecord",
    "Session",
    "SessionStatus",
    "TeleopEvidence",
    "TeleopRecord",
    "Trial",
    "Verification",
    "VerificationLift",
    "record_json",
]

#: The version of the pool's files (session.json, check.json, description batches) this code writes and the
#: newest it reads. Version 1 files are read as they are.
FORMAT_VERSION = 1
#: The sources of a session: the automatic protocol, teleoperation, or a published pool brought in by
#: forcepool.datasets.import_pool (no trials, no logs, an optional session-level image).
AUTO_SOURCE = "auto"
TELEOP_SOURCE = "teleop"
IMPORTED_SOURCE = "imported"


#: The evidence roles of a lift in a session record (a verification lift's, a teleop lift's): the lift that held at
#: F*, and the one one force step below that did not hold.
HELD_AT_F_STAR = "held_at_f_star"
FAILED_BELOW_F_STAR = "failed_below_f_star"


class SessionStatus(StrEnum):
    """How a session ended; stored as its plain value in session.json (a StrEnum is a str, so it compares and
    serialises as one). ``MEASURED`` is also the outcome of a trial that found its force."""

    #: F* found (by the protocol, by teleoperation, or imported from a published pool).
    MEASURED = "measured"
    #: The automatic protocol failed on the object (force limit, drop, no contact): measure it by hand.
    NEEDS_TELEOP = "needs_teleop"
    #: A device failed: the rig needs a look, then the object is measured again.
    DEVICE_FAULT = "device_fault"
    #: Stopped by the operator (Ctrl-C, a signal, a teleop session quit after a lift).
    ABORTED = "aborted"


def _path_text(value: Any) -> Any:
    """A path given as a Path object is stored as its text."""
    return value.as_posix() if isinstance(value, PurePath) else value


def _bad(field: str, value: Any, reason: str) -> ValueError:
    """A cross-field problem in the one-line form of every bad value: ``<field> = <value>: <reason>``."""
    return ValueError(f"{field} = {value!r}: {reason}")


def _utc_time(value: str) -> str:
    try:
        parsed = datetime.fromisoformat(value)
    except ValueError:
        raise ValueError("must be an ISO 8601 time") from None
    if parsed.utcoffset() != timedelta(0):
        raise ValueError("must be in UTC (offset Z or +00:00)")
    return value


#: A mass weighed on the rig, in g: at most the catalog's MAX_MASS_G.
MeasuredMass = Annotated[float, Field(ge=0, le=MAX_MASS_G)]
#: A path relative to the record's directory; a Path object is taken as its text.
PathText = Annotated[str, BeforeValidator(_path_text)]
#: An ISO 8601 time in UTC, kept as the text it was written as.
UtcTime = Annotated[str, AfterValidator(_utc_time)]


class PoolRecord(FrozenModel):
    """Base of every pool record: written with only the keys its writer set, in declaration order."""

    @classmethod
    def of(cls, where: str, **fields: Any) -> Self:
        """The record of these fields; a bad value is a PoolError naming ``where`` and the field (a record the code
        builds is checked like one read from disk)."""
        return validate_model(cls, fields, where, error=PoolError, noun="field")

    def stored(self) -> dict[str, Any]:
        """The record as it is stored: its fields in declaration order, the unset optional ones left out."""
        return self.model_dump(exclude_unset=True)


class Trial(PoolRecord):
    """One trial of a session (an automatic trial, or one lift of a teleop session). Forces in N, times in s.

    ``status`` is how the trial ended: a trial outcome (``measured``, ``dropped``, ...) or a teleop lift's status
    (``held``, ``slipped``, ...). ``image`` and ``log`` are relative to the session directory; once read from the
    pool, :attr:`image_path` and :attr:`log_path` are absolute.
    """

    index: int
    status: str
    force_n: float | None
    slip_events: int
    tightenings: int
    protocol_time_s: float
    wall_time_s: float | None = None
    reason: str | None
    #: Teleop lifts only: the force the operator set for the lift.
    target_force_n: float | None = None
    start_force_n: float | None = None
    peak_force_n: float | None = None
    #: Teleop lifts only: the height of the first slip (mm), and the time from lift to lowered (s).
    slip_at_mm: float | None = None
    lift_time_s: float | None = None
    image: PathText | None
    log: PathText
    #: Teleop lifts only: the lift's role in the accepted F* (held_at_f_star, failed_below_f_star) or None.
    evidence: str | None = None
    #: Set only by an arm that senses its vertical force: the object's mass weighed in this trial (g, see
    #: forcepool.collector.mass_estimate), None when it was below the arm's resolution (mass_below_resolution).
    mass_g_measured: MeasuredMass | None = None
    mass_below_resolution: bool | None = None
    #: The measured gap (mm) when the close settled at the start force: the object's width between the fingers.
    contact_gap_mm: float | None = None

    _session_dir: Path | None = PrivateAttr(default=None)

    def in_session(self, session_dir: Path) -> Trial:
        """This trial, its paths resolved against session_dir."""
        trial = self.model_copy()
        trial._session_dir = session_dir
        return trial

    def _resolved(self, path: str) -> Path:
        return Path(path) if self._session_dir is None else self._session_dir / path

    @property
    def image_path(self) -> Path | None:
        """The pre-grasp image (absolute once read from the pool), or None."""
        return None if self.image is None else self._resolved(self.image)

    @property
    def log_path(self) -> Path:
        """The MCAP log (absolute once read from the pool)."""
        return self._resolved(self.log)


class VerificationLift(PoolRecord):
    """One fixed-force lift that verifies an automatic session's label. Forces in N, times in s.

    ``outcome`` is the lift's outcome (held, slipped, dropped, ...); ``held`` whether the force held (None when the
    lift showed nothing about it); ``evidence`` is held_at_f_star, failed_below_f_star or None; ``log`` is relative
    to the session directory.
    """

    index: int
    target_force_n: float
    outcome: str
    held: bool | None
    reason: str | None
    reached_force_n: float | None
    hold_force_n: float | None
    peak_force_n: float
    slip_events: int
    protocol_time_s: float
    wall_time_s: float
    log: PathText
    evidence: str | None = None


class Verification(PoolRecord):
    """The verification of an automatic session's label (see forcepool.collector.verification): whether a label was
    proven (``f_star_n``, N), from the protocol's ``f_star_protocol_n``, by which lifts, and how it ended."""

    verified: bool
    f_star_n: float | None
    f_star_protocol_n: float
    reason: str
    held_lift: int | None = None
    failed_lift: int | None = None
    ended: str | None = None
    lifts: list[VerificationLift] = []


class TeleopEvidence(PoolRecord):
    """The lifts an operator's F* was accepted on: the held lift at F*, the failed one below it (None at the
    minimum force), and the rule's words."""

    held_trial: int | None
    failed_trial: int | None
    text: str | None


class TeleopRecord(PoolRecord):
    """How a teleoperated session was run: the accepted evidence (None without an accepted F*), the acceptance rule,
    the operator's input mode and command count, the teleop parameters and a device fault, if any."""

    evidence: TeleopEvidence | None
    rule: str
    input: str
    operator_commands: int
    params: dict[str, Any]
    fault: str | None


class ImportOrigin(PoolRecord):
    """Where an imported session comes from: the published file (its absolute path and SHA-256), the line, the row's
    Object text and image, and how the catalog matched the object ("id", "name" or None)."""

    format: str
    file: str
    sha256: str
    line: int
    object: str
    image: str | None
    catalog_match: str | None


class Session(PoolRecord):
    """A session's record: what was measured (the object's catalog snapshot), how (the protocol, the rig, the
    seed), when (ISO 8601 UTC times), by whom (``source``), how it ended (``status``), F* in N and its trials.

    The pool adds ``format_version`` and ``session_id`` when it writes the record. Source-specific parts: an
    automatic session's ``f_star_protocol_n``, ``verified`` and ``verification``; a teleoperated session's ``note``
    and ``teleop``; an imported session's ``image`` (no other source may set it) and ``imported_from``.
    """

    object: dict[str, Any]
    protocol: dict[str, Any]
    rig: dict[str, Any]
    seed: int
    started_at: UtcTime
    ended_at: UtcTime
    source: Annotated[str, Field(min_length=1)]
    status: Annotated[SessionStatus, Field(strict=False)]
    f_star_n: float | None
    f_star_protocol_n: float | None = None
    verified: bool = False
    failure_reason: str | None
    note: str | None = None
    trials: list[Trial]
    image: PathText | None = None
    imported_from: ImportOrigin | None = None
    verification: Verification | None = None
    teleop: TeleopRecord | None = None
    #: Set only by an arm that senses its vertical force: the median of the trials' weighed masses (g), None when
    #: it was below the arm's resolution (mass_resolution_g, g) or no trial weighed the object; ``object.mass_g``
    #: stays the catalog's.
    mass_g_measured: MeasuredMass | None = None
    mass_resolution_g: float | None = None
    mass_below_resolution: bool | None = None
    #: The median of the trials' contact gaps (mm): the object's width between the fingers as the gripper found it
    #: (an object in no catalog has no other); unset when no trial closed on the object.
    width_mm_measured: float | None = None

    @field_validator("f_star_n")
    @classmethod
    def _force(cls, value: float | None) -> float | None:
        if value is not None and not 0 <= value <= MAX_FORCE_N:
            raise ValueError(f"must be a number of newtons in [0, {MAX_FORCE_N:g}]")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> Session:
        self._check_snapshots()
        if datetime.fromisoformat(self.ended_at) < datetime.fromisoformat(self.started_at):
            raise _bad("ended_at", self.ended_at, f"is before started_at {self.started_at!r}")
        if self.status == SessionStatus.MEASURED and self.f_star_n is None:
            raise ValueError(f"a {SessionStatus.MEASURED.value!r} session needs 'f_star_n'")
        if "image" in self.model_fields_set and self.source != IMPORTED_SOURCE:
            raise _bad("image", self.image, f"only {IMPORTED_SOURCE!r} sessions have a session-level 'image'; a "
                                            "measured session keeps its images in its trials")
        if self.source == IMPORTED_SOURCE and self.trials:
            raise _bad("trials", f"{len(self.trials)} trial(s)", f"an {IMPORTED_SOURCE!r} session has no trials "
                                                                   "(it holds a published F* only)")
        seen: set[int] = set()
        for position, trial in enumerate(self.trials):
            if trial.index in seen:
                raise _bad(f"trials[{position}].index", trial.index, "duplicate trial index")
            seen.add(trial.index)
        return self

    def _check_snapshots(self) -> None:
        if not isinstance(self.object.get("id"), str):
            raise _bad("object.id", self.object.get("id"), "the object's catalog snapshot must hold its id")
        mass_g = self.object.get("mass_g")
        if mass_g is not None and (isinstance(mass_g, bool) or not isinstance(mass_g, int | float)
                                   or not 0 < mass_g <= MAX_MASS_G):
            raise _bad("object.mass_g", mass_g, f"must be a number of grams in (0, {MAX_MASS_G:g}]")
        if "version" not in self.protocol:
            raise ValueError("the field 'protocol.version' is required")

    @property
    def object_id(self) -> str:
        """The measured object's id (from its snapshot)."""
        return str(self.object["id"])

    def paths(self) -> list[tuple[str, str | None]]:
        """Every path the record holds, each with the field it is in (``trials[0].log``, ...)."""
        paths: list[tuple[str, str | None]] = []
        if "image" in self.model_fields_set:
            paths.append(("image", self.image))
        for position, trial in enumerate(self.trials):
            paths += [(f"trials[{position}].image", trial.image), (f"trials[{position}].log", trial.log)]
        for position, lift in enumerate(self.verification.lifts if self.verification else []):
            paths.append((f"verification.lifts[{position}].log", lift.log))
        return paths

    def stored_path_problem(self) -> str | None:
        """How a path of a record read from disk is bad (absolute, or with ``..``), or None when none is:
        ``<field> = <value>: <reason>``."""
        for field, value in self.paths():
            if value is None and field.endswith("image"):
                continue
            if not value or Path(value).is_absolute() or ".." in Path(value).parts:
                return f"{field} = {value!r}: must be a path inside the session directory"
        return None


class GraspCheckRecord(PoolRecord):
    """A grasp check's record (``check.json``, see forcepool.collector.grasp_check): the object, protocol and rig
    it ran on, the commanded force and hold (N, s), the F* it was judged against and the session that F* comes
    from, what the grasp did (outcome, forces in N, slips, times in s), the judgement, and the log and image
    (relative to the check's directory)."""

    format_version: Annotated[int, Field(ge=1, le=FORMAT_VERSION)]
    check_id: str
    object: dict[str, Any]
    protocol: dict[str, Any]
    rig: dict[str, Any]
    seed: int
    started_at: str
    ended_at: str
    commanded_force_n: float
    hold_s: float
    f_star_n: float
    f_star_session: str | None
    outcome: str
    reason: str | None
    judgement: str | None
    paper_judgement: str | None
    damaged: bool
    judgement_reason: str
    reached_force_n: float | None
    hold_force_n: float | None
    peak_force_n: float
    sustained_peak_force_n: float
    lift_slip_events: int
    hold_slip_events: int
    held_s: float
    protocol_time_s: float
    crush_force_n: float | None
    simulated: bool
    thresholds: dict[str, float]
    log: PathText
    image: PathText | None

    _dir: Path | None = PrivateAttr(default=None)

    def in_dir(self, check_dir: Path) -> GraspCheckRecord:
        """This record, read from check_dir."""
        record = self.model_copy()
        record._dir = check_dir
        return record

    @property
    def dir(self) -> Path | None:
        """The check's directory once read from the pool (its log and image are relative to it), else None."""
        return self._dir


class DescriptionItem(PoolRecord):
    """One description in a batch file: the object's id, the text, and the ISO 8601 UTC time it was added; for one
    a vision-language model wrote, the model and the version of the prompt it was given."""

    object_id: str
    text: str
    time: str
    model: str | None = None
    prompt_version: str | None = None


class DescriptionBatch(PoolRecord):
    """A description batch file: descriptions added together (by ``collect pool describe``), with the batch's id,
    creation time and origin (``"cli"``, or ``"csv:<path>"`` for a bulk file)."""

    format_version: Annotated[int, Field(ge=1, le=FORMAT_VERSION)]
    batch_id: str | None = None
    created_at: str | None = None
    origin: str = ""
    entries: list[DescriptionItem]


def record_json(record: PoolRecord, extra: dict[str, Any] | None = None, *, ensure_ascii: bool = True) -> str:
    """The JSON text of a record as stored (two-space indent, a final newline), ``extra`` keys first. Raises
    TypeError or ValueError for a value JSON cannot hold."""
    return json.dumps({**(extra or {}), **record.stored()}, indent=2, allow_nan=False, ensure_ascii=ensure_ascii,
                      default=json_default) + "\n"
