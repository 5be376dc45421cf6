"""Tests of the MCAP trial logs: written by TrialLogWriter, read back by the plain mcap reader and ours."""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from forcepool.datasets.trial_log import TOPICS, JsonDecoderFactory, TrialLogWriter, read_trial_log
from forcepool.protocols.errors import ConfigurationError, PoolError

EPOCH_NS = 1_767_225_600_000_000_000
METADATA = {
    "protocol": {"version": "1", "start_force_n": 0.25, "lift_mm": 50.0, "trials": 3},
    "object": {"id": "mustard", "mass_g": 603.0, "size_mm": [50.0, 85.0, 175.0]},
    "rig": {"name": "sim", "loop_hz": 500},
    "trial": {"index": 2, "seed": 42},
}
N_TACTILE = 1000


def write_full_log(path: Path, image: np.ndarray) -> None:
    with TrialLogWriter(path, EPOCH_NS, METADATA) as log:
        log.pregrasp_image(0.5, image)
        log.event(0.6, "transition", "zeroed, closing", state_from="zeroing", state_to="closing")
        log.gripper_command(0.6, 40.0)
        for i in range(N_TACTILE):
            device_t = 1.0 + i * 0.002
            log.tactile(device_t + 0.0003, device_t, (0.1 + i * 1e-3, 0.12 + i * 1e-3), slip=(i == 500))
            if i % 10 == 0:
                log.gripper_state(device_t, 60.0 - i * 0.01, 40.0)
                log.arm_state(device_t, i * 0.01)
        log.arm_command(1.1, 50.0, 5.0)
        log.event(2.0, "slip", "slip detected", force_n=np.float64(1.1))
        log.event(2.0, "tighten", "tighten by 2 mm", gap_mm=38.0)
        log.arm_stop(3.0)
        log.event(3.0, "outcome", "held at 2.25 N", force_n=2.25, state_from="lifting", state_to="done")


def test_plain_mcap_reader_sees_schemas_topics_counts_times_metadata(tmp_path: Path,
                                                                      helpers: SimpleNamespace) -> None:
    path = tmp_path / "trial-2.mcap"
    image = helpers.random_image(3, 480, 640)
    write_full_log(path, image)

    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        assert {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()} == TOPICS
        encodings = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].encoding)
                     for c in summary.channels.values()}
        assert encodings["/tactile"] == ("json", "jsonschema")
        assert encodings["/camera/pregrasp"] == ("protobuf", "protobuf")
        assert encodings["/log"] == ("protobuf", "protobuf")
        tactile_schema = json.loads(next(s for s in summary.schemas.values() if s.name == "forcepool.Tactile").data)
        assert tactile_schema["required"] == ["t_s", "finger_forces_n", "grasp_force_n", "slip"]
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        assert counts == {"/tactile": N_TACTILE, "/gripper/state": 100, "/gripper/command": 1, "/arm/state": 100,
                          "/arm/command": 2, "/camera/pregrasp": 1, "/protocol/events": 4, "/log": 4}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["protocol"] == {"version": "1", "start_force_n": "0.25", "lift_mm": "50.0", "trials": "3"}
        assert metadata["object"]["size_mm"] == "[50.0,85.0,175.0]" and metadata["trial"]["seed"] == "42"

        tactile = list(reader.iter_messages(topics=["/tactile"]))
        _, _, first = tactile[0]
        assert first.log_time == EPOCH_NS + 1_000_300_000 and first.publish_time == EPOCH_NS + 1_000_000_000
        assert json.loads(tactile[500][2].data) == {"t_s": 2.0, "finger_forces_n": [0.6, 0.62],
                                                    "grasp_force_n": pytest.approx(1.22), "slip": True}

        stream.seek(0)
        decoding = make_reader(stream, decoder_factories=[JsonDecoderFactory(), DecoderFactory()])
        decoded = list(decoding.iter_decoded_messages(topics=["/camera/pregrasp", "/log", "/arm/command"]))
    by_topic: dict[str, list] = {}
    for _schema, channel, message, value in decoded:
        by_topic.setdefault(channel.topic, []).append((message, value))
    [(image_message, compressed)] = by_topic["/camera/pregrasp"]
    assert (
        isinstance(compressed, CompressedImage)
        or type(compressed).DESCRIPTOR.full_name == "foxglove.CompressedImage"
    )
    assert compressed.format == "png" and image_message.log_time == EPOCH_NS + 500_000_000
    assert compressed.timestamp.ToNanoseconds() == EPOCH_NS + 500_000_000
    decoded_rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(compressed.data, np.uint8), cv2.IMREAD_COLOR),
                               cv2.COLOR_BGR2RGB)
    assert np.array_equal(decoded_rgb, image)  # pixel-exact
    assert [v.message for _, v in by_topic["/log"]][-1] == "[outcome] held at 2.25 N"
    assert [v for _, v in by_topic["/arm/command"]] == [
        {"t_s": 1.1, "target_height_mm": 50.0, "speed_mm_s": 5.0, "stop": False},
        {"t_s": 3.0, "target_height_mm": None, "speed_mm_s": None, "stop": True}]


def test_read_trial_log_round_trip(tmp_path: Path, helpers: SimpleNamespace) -> None:
    path = tmp_path / "trial.mcap"
    image = helpers.random_image(5, 48, 64)
    write_full_log(path, image)
    log = read_trial_log(path)
    assert log.complete and log.epoch_ns == EPOCH_NS
    assert log.metadata == METADATA  # strings stay strings, the rest comes back decoded
    assert list(log.tactile.columns) == ["log_t_s", "t_s", "left_force_n", "right_force_n", "grasp_force_n",
                                         "slip"]
    assert len(log.tactile) == N_TACTILE and log.tactile["slip"].sum() == 1
    assert log.tactile["t_s"].iloc[0] == 1.0 and log.tactile["log_t_s"].iloc[0] == pytest.approx(1.0003)
    assert np.allclose(log.tactile["grasp_force_n"], log.tactile["left_force_n"] + log.tactile["right_force_n"])
    assert len(log.gripper_state) == 100 and log.gripper_commands["gap_mm"].tolist() == [40.0]
    assert log.arm_commands["stop"].tolist() == [False, True]
    assert [e["kind"] for e in log.events] == ["transition", "slip", "tighten", "outcome"]
    assert log.events[-1] == {"t_s": 3.0, "kind": "outcome", "text": "held at 2.25 N", "state_from": "lifting",
                              "state_to": "done", "fields": {"force_n": 2.25}}
    assert log.log_lines[0] == {"t_s": 0.6, "level": "INFO", "text": "[transition] zeroed, closing"}
    assert np.array_equal(log.pregrasp_image, image) and log.pregrasp_t_s == 0.5


def test_log_cut_short_is_read_as_far_as_it_goes(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    writer = TrialLogWriter(path, 0, METADATA)
    for i in range(40_000):  # several 1 MiB chunks reach the disk
        writer.tactile(i * 0.002, i * 0.002, (0.5, 0.5), False)
    writer._stream.flush()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes())  # what a killed process leaves
    writer.close()
    log = read_trial_log(cut)
    assert not log.complete and 0 < len(log.tactile) < 40_000
    assert log.metadata["trial"] == {"index": 2, "seed": 42}
    assert read_trial_log(path).complete


def test_bad_input_is_a_typed_error(tmp_path: Path) -> None:
    with pytest.raises(PoolError, match="not a readable trial log|cannot read"):
        (tmp_path / "junk.mcap").write_bytes(b"not an mcap at all")
        read_trial_log(tmp_path / "junk.mcap")
    with pytest.raises(PoolError, match="cannot read trial log"):
        read_trial_log(tmp_path / "missing.mcap")
    with pytest.raises(ConfigurationError, match="epoch_ns"):
        TrialLogWriter(tmp_path / "a.mcap", -1, METADATA)
    with pytest.raises(ConfigurationError, match="cannot encode as JSON"):
        TrialLogWriter(tmp_path / "b.mcap", 0, {"rig": {"port": object()}})
    with TrialLogWriter(tmp_path / "c.mcap", 0, METADATA) as log:
        with pytest.raises(ConfigurationError, match=r"\(H, W, 3\) uint8"):
            log.pregrasp_image(0.0, np.zeros((4, 4), dtype=np.float32))
        with pytest.raises(ConfigurationError, match="before the log's epoch"):
            log.arm_state(-1.0, 0.0)
    with pytest.raises(PoolError, match="closed"):
        log.event(1.0, "outcome", "late")
    log.close()  # safe twice


def test_tactile_logging_cost(tmp_path: Path, record_property) -> None:  # type: ignore[no-untyped-def]
    n = 20_000
    with TrialLogWriter(tmp_path / "perf.mcap", 0, METADATA) as log:
        start = time.perf_counter()
        for i in range(n):
            log.tactile(i * 0.002, i * 0.002, (0.1 + i * 1e-6, 0.2), i % 97 == 0)
        per_message_us = (time.perf_counter() - start) / n * 1e6
    record_property("tactile_us_per_message", per_message_us)
    print(f"tactile logging: {per_message_us:.1f} us per message")
    assert per_message_us < 200  # generous bound for slow CI; measured ~16 us on the dev machine
    assert len(read_trial_log(tmp_path / "perf.mcap").tactile) == n


def test_damaged_files_are_read_or_a_pool_error(tmp_path: Path, helpers: SimpleNamespace) -> None:
    """Cuts and bit flips anywhere in a log give a TrialLog or a PoolError, never another exception."""
    import random

    path = tmp_path / "good.mcap"
    write_full_log(path, helpers.random_image(1))
    data = path.read_bytes()
    rng = random.Random(1234)
    damaged = tmp_path / "damaged.mcap"
    outcomes = {"read": 0, "error": 0}
    for k in range(120):
        blob = bytearray(data)
        if k % 2:
            blob = blob[: rng.randrange(len(blob))]
        else:
            for _ in range(3):
                blob[rng.randrange(len(blob))] ^= 0xFF
        damaged.write_bytes(bytes(blob))
        try:
            read_trial_log(damaged)
            outcomes["read"] += 1
        except PoolError as exc:
            assert str(damaged) in str(exc)
            outcomes["error"] += 1
    assert outcomes["read"] > 0 and outcomes["error"] > 0
