"""MCAP trial logs: one file per trial with every sensor reading, command and protocol event.

Topics (JSON schemas, message encoding "json", unless noted):

- ``/tactile``: ``{t_s, finger_forces_n: [left, right], grasp_force_n, slip}`` at the loop rate.
- ``/gripper/state``: ``{t_s, gap_mm, commanded_gap_mm}``; ``/gripper/command``: ``{t_s, gap_mm}``.
- ``/arm/state``: ``{t_s, height_mm}``; ``/arm/command``: ``{t_s, target_height_mm, speed_mm_s, stop}``
  (a stop has ``stop: true`` and nulls for target and speed).
- ``/camera/pregrasp``: ``foxglove.CompressedImage`` (protobuf), PNG.
- ``/protocol/events``: ``{t_s, kind, text, state_from, state_to, fields}``; ``/log``: ``foxglove.Log``
  (protobuf), the same events as text.

Metadata records: ``protocol``, ``object``, ``rig``, ``trial`` as given by the caller, plus ``forcepool_log``
(format version and epoch). Values are strings, JSON-encoded where the value is not a string.

Times: the writer's methods take seconds (floats) relative to the session epoch ``epoch_ns`` given at open
(nanoseconds; wall clock on hardware, 0 or any origin on the simulation). ``log_time`` is the host receipt
time, ``publish_time`` the device's timestamp where the device has one (``tactile``), else the same time.
"""

from __future__ import annotations

import json
import logging
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any, Callable

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.message import DecodeError
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Schema
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set
from zstandard import ZstdError

if TYPE_CHECKING:  # pandas costs a third of a second to import: only the table readers load it
    import pandas as pd

from forcepool.datasets._json import json_default
from forcepool.protocols.errors import ConfigurationError, PoolError

__all__ = [
    "LOG_FORMAT_VERSION", "TOPICS", "JsonDecoderFactory", "LogChannel", "MessageTee", "TrialLog", "TrialLogWriter",
    "encode_png", "log_channels", "read_trial_log",
]

logger = logging.getLogger(__name__)

LOG_FORMAT_VERSION = 1
#: The metadata record names the collector is expected to give.
STANDARD_METADATA = ("protocol", "object", "rig", "trial")
_OWN_METADATA = "forcepool_log"

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}


@dataclass(frozen=True)
class FlatTopic:
    """A JSON topic of flat records, declared once: its schema name and its fields (in order) with their JSON
    types. The writer's payloads, the MCAP schema and the reader's table columns all come from it."""

    schema_name: str
    fields: dict[str, dict[str, Any]]

    def schema(self) -> dict[str, Any]:
        """The JSON schema registered in the MCAP file."""
        return {"type": "object", "properties": self.fields, "required": list(self.fields)}


#: The state and command topics, one row per message in the reader's tables.
FLAT_TOPICS: dict[str, FlatTopic] = {
    "/gripper/state": FlatTopic("forcepool.GripperState",
                                {"t_s": _NUM, "gap_mm": _NUM, "commanded_gap_mm": _NUM_OR_NULL}),
    "/gripper/command": FlatTopic("forcepool.GripperCommand", {"t_s": _NUM, "gap_mm": _NUM}),
    "/arm/state": FlatTopic("forcepool.ArmState", {"t_s": _NUM, "height_mm": _NUM}),
    "/arm/command": FlatTopic("forcepool.ArmCommand", {"t_s": _NUM, "target_height_mm": _NUM_OR_NULL,
                                                       "speed_mm_s": _NUM_OR_NULL, "stop": {"type": "boolean"}}),
}
# /tactile is not flat (the two finger forces are one array, and the table adds the host receipt time) and the
# events are not a table: both are declared on their own.
_JSON_SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    "/tactile": ("forcepool.Tactile", {
        "type": "object",
        "properties": {"t_s": _NUM, "finger_forces_n": {"type": "array", "items": _NUM, "minItems": 2,
                                                        "maxItems": 2},
                       "grasp_force_n": _NUM, "slip": {"type": "boolean"}},
        "required": ["t_s", "finger_forces_n", "grasp_force_n", "slip"]}),
    **{topic: (flat.schema_name, flat.schema()) for topic, flat in FLAT_TOPICS.items()},
    "/protocol/events": ("forcepool.ProtocolEvent", {
        "type": "object",
        "properties": {"t_s": _NUM, "kind": {"type": "string"}, "text": {"type": "string"},
                       "state_from": {"type": ["string", "null"]}, "state_to": {"type": ["string", "null"]},
                       "fields": {"type": "object"}},
        "required": ["t_s", "kind", "text", "state_from", "state_to", "fields"]}),
}
_PROTOBUF_TOPICS: dict[str, type[CompressedImage] | type[Log]] = {"/camera/pregrasp": CompressedImage, "/log": Log}
#: Every topic of a trial log, with its schema name.
TOPICS: dict[str, str] = {**{t: s for t, (s, _) in _JSON_SCHEMAS.items()},
                          **{t: c.DESCRIPTOR.full_name for t, c in _PROTOBUF_TOPICS.items()}}


@dataclass(frozen=True)
class LogChannel:
    """One topic of a trial log as MCAP and Foxglove declare it: its message encoding ("json", "protobuf") and its
    schema (name, encoding "jsonschema" or "protobuf", and the schema's bytes)."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


def log_channels() -> list[LogChannel]:
    """The channels of every trial log, in the order they are registered: the same for the files and the live
    view, so a Foxglove layout opens both."""
    channels = [LogChannel(topic, "json", name, "jsonschema", json.dumps(schema).encode())
                for topic, (name, schema) in _JSON_SCHEMAS.items()]
    channels += [LogChannel(topic, "protobuf", message_class.DESCRIPTOR.full_name, "protobuf",
                            build_file_descriptor_set(message_class).SerializeToString())
                 for topic, message_class in _PROTOBUF_TOPICS.items()]
    return channels


#: Called with each message a writer logs: its topic, its log time in ns and its encoded bytes (see TrialLogWriter).
MessageTee = Callable[[str, int, bytes], None]

#: What a damaged or cut-short file can raise from the mcap, zstd and protobuf layers.
_DAMAGED = (McapError, EOFError, ValueError, KeyError, TypeError, IndexError, struct.error, ZstdError, DecodeError)

_ENCODE = json.JSONEncoder(separators=(",", ":"), allow_nan=True).encode
_TACTILE_FORMAT = '{"t_s":%r,"finger_forces_n":[%r,%r],"grasp_force_n":%r,"slip":%s}'
_EVENT_LEVELS = {"fault": Log.ERROR, "error": Log.ERROR, "abort": Log.WARNING, "warning": Log.WARNING}


_ENCODE_ANY = json.JSONEncoder(separators=(",", ":"), default=json_default).encode


def _metadata_strings(name: str, values: Mapping[str, Any]) -> tuple[dict[str, str], list[str]]:
    """The record's values as strings, and the keys whose values were JSON-encoded (not strings)."""
    if not isinstance(values, Mapping):
        raise ConfigurationError(f"trial log metadata {name!r} must be a dict, got {type(values).__name__}")
    out: dict[str, str] = {}
    json_keys: list[str] = []
    for key, value in values.items():
        if isinstance(value, str):
            out[str(key)] = value
            continue
        try:
            out[str(key)] = _ENCODE_ANY(value)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"trial log metadata {name}.{key}: cannot encode as JSON: {exc}") from None
        json_keys.append(str(key))
    return out, json_keys


def encode_png(rgb: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 RGB image as PNG bytes."""
    image = np.asarray(rgb)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ConfigurationError(f"an image must be an (H, W, 3) uint8 RGB array, got {image.dtype} {image.shape}")
    ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise PoolError("PNG encoding of an image failed")
    return png.tobytes()


#: The MCAP chunk size of a trial log, in bytes (see TrialLogWriter).
CHUNK_BYTES = 64 * 1024

class TrialLogWriter:
    """Writes one trial's MCAP log (zstd chunks). A context manager; close() finishes the file.

    Args:
        path: the .mcap file to create (its parent must exist).
        epoch_ns: the session epoch in nanoseconds; every t_s given to the methods is seconds after it.
        metadata: metadata records by name (``protocol``, ``object``, ``rig``, ``trial``), each a dict whose
            values are stored as strings (JSON-encoded where not a string).
        tee: also given every message as it is written (the live view), after the file has it.
    """

    def __init__(self, path: Path, epoch_ns: int, metadata: Mapping[str, Mapping[str, Any]],
                 tee: MessageTee | None = None) -> None:
        if isinstance(epoch_ns, bool) or not isinstance(epoch_ns, int) or epoch_ns < 0:
            raise ConfigurationError(f"epoch_ns must be a non-negative int of nanoseconds, got {epoch_ns!r}")
        if not isinstance(metadata, Mapping):
            raise ConfigurationError(f"trial log metadata must be a dict of dicts, got {type(metadata).__name__}")
        if _OWN_METADATA in metadata:
            raise ConfigurationError(f"trial log metadata name {_OWN_METADATA!r} is reserved")
        encoded: dict[str, dict[str, str]] = {}
        json_keys: dict[str, list[str]] = {}
        for name, values in metadata.items():
            encoded[str(name)], json_keys[str(name)] = _metadata_strings(str(name), values)
        missing = [name for name in STANDARD_METADATA if name not in encoded]
        if missing:
            logger.warning("trial log %s: metadata lacks %s", path, ", ".join(missing))
        self.path = Path(path)
        self.epoch_ns = epoch_ns
        self._closed = False
        try:
            self._stream: IO[bytes] = open(self.path, "wb")
        except OSError as exc:
            raise PoolError(f"{self.path}: cannot create trial log: {exc}") from None
        # 64 KB chunks (mcap's default is 1 MB) reach the disk about every second of a trial's data, so a full
        # disk shows within a second or two, not after ten.
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD, chunk_size=CHUNK_BYTES)
        self._writer.start(profile="", library="forcepool")
        self._channels: dict[str, int] = {}
        for channel in log_channels():
            schema_id = self._writer.register_schema(name=channel.schema_name, encoding=channel.schema_encoding,
                                                     data=channel.schema_data)
            self._channels[channel.topic] = self._writer.register_channel(
                topic=channel.topic, message_encoding=channel.message_encoding, schema_id=schema_id)
        self._writer.add_metadata(_OWN_METADATA, {"format_version": str(LOG_FORMAT_VERSION),
                                                  "epoch_ns": str(epoch_ns),
                                                  "json_keys": _ENCODE(json_keys)})
        for name, values in encoded.items():
            self._writer.add_metadata(name, values)
        # Bound methods and ids cached: the tactile path runs ~500 times per simulated second.
        self._add = self._writer.add_message if tee is None else self._teed(self._writer.add_message, tee)
        self._tactile_id = self._channels["/tactile"]

    def _teed(self, add: Callable[[int, int, bytes, int], None], tee: MessageTee) -> Callable[[int, int, bytes, int],
                                                                                             None]:
        topics = {channel_id: topic for topic, channel_id in self._channels.items()}

        def add_and_tee(channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
            add(channel_id, log_time, data, publish_time)
            tee(topics[channel_id], log_time, data)

        return add_and_tee

    # -- time ---------------------------------------------------------------------------------------------
    def _ns(self, t_s: float) -> int:
        ns = self.epoch_ns + round(t_s * 1e9)
        if ns < 0:
            raise ConfigurationError(f"time {t_s} s is before the log's epoch origin")
        return ns

    def _json(self, topic: str, t_s: float, payload: dict[str, Any]) -> None:
        if self._closed:
            raise PoolError(f"{self.path}: trial log is closed")
        ns = self._ns(t_s)
        self._add(self._channels[topic], ns, _ENCODE(payload).encode(), ns)

    def _flat(self, topic: str, t_s: float, **values: Any) -> None:
        """Log one record of a flat topic: its time and every other field of its declaration."""
        payload = {"t_s": t_s, **values}
        assert list(payload) == list(FLAT_TOPICS[topic].fields), f"{topic}: fields {list(payload)}"
        self._json(topic, t_s, payload)

    # -- topics -------------------------------------------------------------------------------------------
    def tactile(self, log_t_s: float, device_t_s: float, finger_forces_n: tuple[float, float] | list[float],
                slip: bool) -> None:
        """Log one tactile reading: host receipt time and device time in seconds after the epoch, the two
        fingers' normal forces [left, right] in newtons (grasp force is their sum) and the slip flag."""
        if self._closed:
            raise PoolError(f"{self.path}: trial log is closed")
        t = float(device_t_s)
        left = float(finger_forces_n[0])
        right = float(finger_forces_n[1])
        total = left + right
        if total - total == 0.0 and t - t == 0.0:  # all finite: the fast, strict-JSON path
            data = (_TACTILE_FORMAT % (t, left, right, total, "true" if slip else "false")).encode()
        else:
            data = _ENCODE({"t_s": t, "finger_forces_n": [left, right], "grasp_force_n": total,
                            "slip": bool(slip)}).encode()
        epoch = self.epoch_ns
        self._add(self._tactile_id, epoch + round(log_t_s * 1e9), data, epoch + round(t * 1e9))

    def gripper_state(self, t_s: float, gap_mm: float, commanded_gap_mm: float | None) -> None:
        """Log the gripper's measured inter-finger gap and the gap it was commanded to, in millimetres."""
        self._flat("/gripper/state", t_s, gap_mm=float(gap_mm),
                   commanded_gap_mm=None if commanded_gap_mm is None else float(commanded_gap_mm))

    def gripper_command(self, t_s: float, gap_mm: float) -> None:
        """Log a gripper command as it is sent: the target inter-finger gap in millimetres."""
        self._flat("/gripper/command", t_s, gap_mm=float(gap_mm))

    def arm_state(self, t_s: float, height_mm: float) -> None:
        """Log the arm's measured lift height in millimetres."""
        self._flat("/arm/state", t_s, height_mm=float(height_mm))

    def arm_command(self, t_s: float, target_height_mm: float, speed_mm_s: float) -> None:
        """Log an arm move command as it is sent: target height (mm) and speed (mm/s)."""
        self._flat("/arm/command", t_s, target_height_mm=float(target_height_mm), speed_mm_s=float(speed_mm_s),
                   stop=False)

    def arm_stop(self, t_s: float) -> None:
        """Log an arm stop command as it is sent."""
        self._flat("/arm/command", t_s, target_height_mm=None, speed_mm_s=None, stop=True)

    def pregrasp_image(self, t_s: float, rgb: np.ndarray, frame_id: str = "wrist_camera") -> bytes:
        """Log the pre-grasp image, an (H, W, 3) uint8 RGB array, as a PNG foxglove.CompressedImage.

        Returns the PNG, for a caller that also keeps the image as a file.
        """
        if self._closed:
            raise PoolError(f"{self.path}: trial log is closed")
        png = encode_png(rgb)
        ns = self._ns(t_s)
        message = CompressedImage(frame_id=frame_id, data=png, format="png")
        message.timestamp.FromNanoseconds(ns)
        self._add(self._channels["/camera/pregrasp"], ns, message.SerializeToString(), ns)
        return png

    def event(self, t_s: float, kind: str, text: str, **fields: Any) -> None:
        """Log a protocol event on /protocol/events (JSON) and its text on /log (foxglove.Log).

        kind is "transition", "slip", "tighten", "outcome", "fault", ...; state_from and state_to, if given
        in fields, are stored as their own keys, the rest under "fields".
        """
        if self._closed:
            raise PoolError(f"{self.path}: trial log is closed")
        state_from = fields.pop("state_from", None)
        state_to = fields.pop("state_to", None)
        ns = self._ns(t_s)
        try:
            data = _ENCODE_ANY({"t_s": t_s, "kind": str(kind), "text": str(text),
                                "state_from": None if state_from is None else str(state_from),
                                "state_to": None if state_to is None else str(state_to), "fields": fields})
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"event {kind!r}: fields cannot be encoded as JSON: {exc}") from None
        self._add(self._channels["/protocol/events"], ns, data.encode(), ns)
        log = Log(level=_EVENT_LEVELS.get(str(kind), Log.INFO), message=f"[{kind}] {text}",
                  name="forcepool.protocol")
        log.timestamp.FromNanoseconds(ns)
        self._add(self._channels["/log"], ns, log.SerializeToString(), ns)

    # -- lifetime -----------------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the file (summary, index, footer) and close it. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> TrialLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # Finish the file even when the trial failed: the log up to the failure is what explains it.
        self.close()


class JsonDecoderFactory(McapDecoderFactory):
    """Decodes messages with message encoding "json" into Python objects (for mcap's iter_decoded_messages)."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return json.loads


@dataclass
class TrialLog:
    """A trial log read back. Times are seconds after the log's epoch.

    Attributes:
        path: the file read.
        epoch_ns: the session epoch in nanoseconds.
        metadata: metadata records by name; values the writer JSON-encoded come back decoded, strings stay
            strings (for a file forcepool did not write, every value that reads as JSON is decoded).
        tactile: DataFrame with log_t_s, t_s (device time), left_force_n, right_force_n, grasp_force_n, slip.
        gripper_state: DataFrame t_s, gap_mm, commanded_gap_mm. gripper_commands: DataFrame t_s, gap_mm.
        arm_state: DataFrame t_s, height_mm. arm_commands: DataFrame t_s, target_height_mm, speed_mm_s, stop.
        events: the /protocol/events messages as dicts. log_lines: the /log messages as dicts t_s, level, text.
        pregrasp_image: the decoded (H, W, 3) uint8 RGB pre-grasp image, or None. pregrasp_t_s: its time.
        complete: False when the file had no summary (a writer killed before close()); what was read is kept.
    """

    path: Path
    epoch_ns: int
    metadata: dict[str, dict[str, Any]]
    tactile: pd.DataFrame
    gripper_state: pd.DataFrame
    gripper_commands: pd.DataFrame
    arm_state: pd.DataFrame
    arm_commands: pd.DataFrame
    events: list[dict[str, Any]] = field(default_factory=list)
    log_lines: list[dict[str, Any]] = field(default_factory=list)
    pregrasp_image: np.ndarray | None = None
    pregrasp_t_s: float | None = None
    complete: bool = True


def _decode_metadata_value(value: str) -> Any:
    try:
        return json.loads(value)
    except ValueError:
        return value


_COLUMNS = {
    "/tactile": ["log_t_s", "t_s", "left_force_n", "right_force_n", "grasp_force_n", "slip"],
    **{topic: list(flat.fields) for topic, flat in FLAT_TOPICS.items()},
}


@dataclass
class _RawLog:
    """What a pass over a trial log's messages gathered, before it becomes tables."""

    rows: dict[str, list[Any]] = field(default_factory=lambda: {topic: [] for topic in _COLUMNS})
    events: list[dict[str, Any]] = field(default_factory=list)
    log_lines: list[dict[str, Any]] = field(default_factory=list)
    image: np.ndarray | None = None
    image_t_ns: int | None = None
    metadata: dict[str, dict[str, Any]] = field(default_factory=dict)
    complete: bool = True

    def take(self, path: Path, topic: str, log_time_ns: int, decoded: Any) -> None:
        """Keep one decoded message of topic."""
        if topic == "/tactile":
            left, right = decoded["finger_forces_n"]
            self.rows[topic].append((log_time_ns, decoded["t_s"], left, right, decoded["grasp_force_n"],
                                     decoded["slip"]))
        elif topic in _COLUMNS:
            self.rows[topic].append(tuple(decoded[c] for c in _COLUMNS[topic]))
        elif topic == "/protocol/events":
            self.events.append(decoded)
        elif topic == "/log":
            self.log_lines.append({"t_ns": log_time_ns, "level": Log.Level.Name(decoded.level),
                                   "text": decoded.message})
        elif topic == "/camera/pregrasp":
            bgr = cv2.imdecode(np.frombuffer(decoded.data, dtype=np.uint8), cv2.IMREAD_COLOR)
            if bgr is None:
                raise PoolError(f"{path}: the pre-grasp image ({decoded.format}) does not decode")
            self.image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            self.image_t_ns = log_time_ns


def _read_raw(path: Path) -> _RawLog:
    """Every message and metadata record of the file; a file cut short is read in file order as far as it goes."""
    raw = _RawLog()
    with open(path, "rb") as stream:
        factories = [JsonDecoderFactory(), ProtobufDecoderFactory()]
        reader = make_reader(stream, validate_crcs=True, decoder_factories=factories)
        try:
            summary = reader.get_summary()
        except _DAMAGED as exc:
            logger.warning("trial log %s has no readable summary (%s); reading it linearly", path, exc)
            summary = None
        raw.complete = summary is not None
        if raw.complete:
            raw.metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
        else:
            stream.seek(0)
            reader = NonSeekingReader(stream, validate_crcs=True, decoder_factories=factories)
        # A cut file is read in file order: sorting would need the whole stream, and it ends in an error.
        try:
            for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=raw.complete):
                raw.take(path, channel.topic, message.log_time, decoded)
        except _DAMAGED as exc:
            if raw.complete:
                raise
            logger.warning("trial log %s ends early: %s: %s", path, type(exc).__name__, exc)
        if not raw.complete:
            # Metadata records sit before the first chunk; a linear pass finds them in a cut file.
            stream.seek(0)
            try:
                for record in NonSeekingReader(stream).iter_metadata():
                    raw.metadata[record.name] = dict(record.metadata)
            except _DAMAGED as exc:
                logger.warning("trial log %s: metadata read stopped early: %s: %s", path, type(exc).__name__, exc)
    return raw


def _decode_metadata(path: Path, metadata: dict[str, dict[str, Any]]) -> tuple[int, dict[str, dict[str, Any]]]:
    """The log's epoch (ns) and its metadata records with their JSON values decoded."""
    own = metadata.pop(_OWN_METADATA, {})
    try:
        epoch_ns = int(own.get("epoch_ns", 0))
        json_keys: dict[str, list[str]] | None = json.loads(own["json_keys"]) if "json_keys" in own else None
    except ValueError as exc:
        raise PoolError(f"{path}: bad {_OWN_METADATA} metadata record: {exc}") from None
    decoded: dict[str, dict[str, Any]] = {}
    for name, values in metadata.items():
        if json_keys is None:  # not written by forcepool: decode whatever reads as JSON
            decoded[name] = {k: _decode_metadata_value(v) for k, v in values.items()}
            continue
        keys = set(json_keys.get(name, ()))
        try:
            decoded[name] = {k: json.loads(v) if k in keys else v for k, v in values.items()}
        except ValueError as exc:
            raise PoolError(f"{path}: metadata record {name!r} holds a value that is not JSON: {exc}") from None
    return epoch_ns, decoded


def read_trial_log(path: Path) -> TrialLog:
    """Read a trial log written by :class:`TrialLogWriter`. Raises PoolError naming the file if it is not a
    readable MCAP; a file cut short (writer killed) is read as far as it goes, with ``complete=False``."""
    import pandas as pd

    path = Path(path)
    try:
        raw = _read_raw(path)
    except OSError as exc:
        raise PoolError(f"{path}: cannot read trial log: {exc}") from None
    except _DAMAGED as exc:
        raise PoolError(f"{path}: not a readable trial log: {type(exc).__name__}: {exc}") from None
    epoch_ns, metadata = _decode_metadata(path, raw.metadata)
    frames: dict[str, pd.DataFrame] = {}
    for topic, columns in _COLUMNS.items():
        frame = pd.DataFrame(raw.rows[topic], columns=columns)
        if topic == "/tactile":
            frame["log_t_s"] = (frame["log_t_s"].astype("int64") - epoch_ns) / 1e9
            frame["slip"] = frame["slip"].astype(bool)
        frames[topic] = frame
    log_lines = [{"t_s": (line["t_ns"] - epoch_ns) / 1e9, "level": line["level"], "text": line["text"]}
                 for line in raw.log_lines]
    return TrialLog(path=path, epoch_ns=epoch_ns, metadata=metadata, tactile=frames["/tactile"],
                    gripper_state=frames["/gripper/state"], gripper_commands=frames["/gripper/command"],
                    arm_state=frames["/arm/state"], arm_commands=frames["/arm/command"], events=raw.events,
                    log_lines=log_lines, pregrasp_image=raw.image,
                    pregrasp_t_s=None if raw.image_t_ns is None else (raw.image_t_ns - epoch_ns) / 1e9,
                    complete=raw.complete)
