"""The live view: a sim run's topics served over a Foxglove WebSocket server, watched here by a real WebSocket
client speaking Foxglove's protocol (subscribe, then binary message frames), decoded with the advertised schemas."""

from __future__ import annotations

import asyncio
import base64
import json
import re
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

COLLECT = str(Path(sys.executable).with_name("collect"))
# Foxglove's message-data frame: opcode 1, the subscription id (uint32) and the log time in ns (uint64), little-endian
_MESSAGE_DATA = struct.Struct("<BIQ")
# Generous: a loaded 2-core machine may take a while to import, build the world and start the server
_TIMEOUT_S = 120.0


def _matches_json_schema(message: dict[str, Any], schema: dict[str, Any]) -> bool:
    """The message has every required field, and each field the schema declares has the declared JSON type."""
    types = {"number": (int, float), "boolean": (bool,), "string": (str,), "array": (list,), "object": (dict,),
             "null": (type(None),)}
    for name in schema["required"]:
        declared = schema["properties"][name]["type"]
        allowed = tuple(t for kind in ([declared] if isinstance(declared, str) else declared) for t in types[kind])
        if name not in message or not isinstance(message[name], allowed):
            return False
    return True


def _protobuf_class(channel: dict[str, Any]) -> Any:
    """The message class a protobuf channel advertises (its schema is a base64 FileDescriptorSet)."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def _watch(url: str, topics: list[str], per_topic: int) -> tuple[dict[str, dict[str, Any]], dict[str, list]]:
    """Subscribe to topics and collect per_topic message payloads of each; returns the advertised channels too."""
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as connection:
        channels: dict[str, dict[str, Any]] = {}
        while not all(topic in channels for topic in topics):
            frame = await connection.recv()
            if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                channels.update({c["topic"]: c for c in json.loads(frame)["channels"]})
        by_subscription = {index: topic for index, topic in enumerate(topics)}
        await connection.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": index, "channelId": channels[topic]["id"]} for index, topic in by_subscription.items()]}))
        received: dict[str, list[bytes]] = {topic: [] for topic in topics}
        while any(len(payloads) < per_topic for payloads in received.values()):
            frame = await connection.recv()
            if isinstance(frame, bytes) and frame[0] == 1:
                _opcode, subscription, _log_time_ns = _MESSAGE_DATA.unpack_from(frame)
                received[by_subscription[subscription]].append(frame[_MESSAGE_DATA.size:])
        return channels, received


def test_a_sim_run_serves_its_topics_live_and_they_decode_with_the_advertised_schemas(tmp_path: Path) -> None:
    run = subprocess.Popen([COLLECT, "run", "--object", "mustard", "--live", "--live-port", "0", "--json",
                            "--pool", str(tmp_path / "pool")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert run.stderr is not None
        url = None
        for line in run.stderr:
            found = re.search(r"live view: (ws://\S+)", line)
            if found:
                url = found.group(1)
                break
        assert url is not None, "the run printed no live view URL"
        channels, received = asyncio.run(asyncio.wait_for(_watch(url, ["/tactile", "/log"], per_topic=3),
                                                          _TIMEOUT_S))
        tactile_schema = json.loads(channels["/tactile"]["schema"])
        assert channels["/tactile"]["encoding"] == "json"
        for payload in received["/tactile"]:
            sample = json.loads(payload)
            assert _matches_json_schema(sample, tactile_schema)
            assert sample["grasp_force_n"] == pytest.approx(sum(sample["finger_forces_n"]))
        log_class = _protobuf_class(channels["/log"])
        texts = [log_class.FromString(payload).message for payload in received["/log"]]
        assert all(text.startswith("[") for text in texts)  # "[kind] text", as the trial log's /log has it
        assert run.wait(timeout=_TIMEOUT_S) == 0  # the run goes on to its end, watched or not
    finally:
        run.kill()
        run.wait()


def test_live_with_several_jobs_is_refused_in_one_line(tmp_path: Path) -> None:
    result = subprocess.run([COLLECT, "run", "--all", "--jobs", "2", "--live", "--pool", str(tmp_path / "pool")],
                            capture_output=True, text=True, timeout=_TIMEOUT_S)
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert "--live shows one object at a time" in result.stderr


def test_a_taken_port_is_a_clear_error(tmp_path: Path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run([COLLECT, "run", "--object", "egg", "--live", "--live-port", str(port),
                                 "--pool", str(tmp_path / "pool")], capture_output=True, text=True,
                                timeout=_TIMEOUT_S)
    assert result.returncode != 0 and "Traceback" not in result.stderr
    assert f"live view on 127.0.0.1:{port}" in result.stderr
    assert not (tmp_path / "pool" / "objects").exists()  # nothing measured, nothing half-written


def test_the_shipped_layout_is_current_and_names_only_logged_topics_and_fields() -> None:
    from forcepool.collector.live_layout import foxglove_layout_json
    from forcepool.datasets.trial_log import log_channels

    shipped = (Path(__file__).parents[2] / "docs" / "foxglove-layout.json").read_text(encoding="utf-8")
    assert shipped.strip() == foxglove_layout_json(), "regenerate docs/foxglove-layout.json (see live_layout.py)"
    channels = {channel.topic: channel for channel in log_channels()}
    paths = re.findall(r'"(?:value|imageTopic|topicToRender)":"(/[^"]+)"', shipped)
    assert len(paths) >= 9
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in channels, path
        if field:
            schema = json.loads(channels[topic].schema_data)
            assert field.split("[")[0] in schema["properties"], path
