"""The pool's record models write the JSON the dict-building writers wrote, key for key and in order, and read it."""

from __future__ import annotations

import json
from typing import Any

import pytest

from forcepool.datasets.records import FORMAT_VERSION, Session, SessionStatus, Trial, record_json
from forcepool.protocols.errors import PoolError

_POOL_KEYS = {"format_version": FORMAT_VERSION, "session_id": "20260101T000000000000Z-abcdef"}


def _auto_session() -> dict[str, Any]:
    """An automatic session as the campaign wrote it before the models, keys in its order."""
    trial = {"index": 1, "status": "measured", "force_n": 1.25, "slip_events": 2, "tightenings": 1,
             "protocol_time_s": 12.5, "wall_time_s": 3.25, "reason": None, "start_force_n": 0.25,
             "peak_force_n": 1.5, "image": "images/trial-1.png", "log": "logs/trial-1.mcap"}
    lift = {"index": 1, "target_force_n": 1.25, "outcome": "held", "held": True, "reason": None,
            "reached_force_n": 1.25, "hold_force_n": 1.2, "peak_force_n": 1.3, "slip_events": 0,
            "protocol_time_s": 4.0, "wall_time_s": 1.0, "log": "logs/verify-1.mcap", "evidence": "held_at_f_star"}
    return {
        "object": {"id": "mustard", "name": "mustard bottle", "mass_g": 603.0}, "protocol": {"version": "2"},
        "rig": {"name": "sim"}, "seed": 3, "started_at": "2026-01-01T00:00:00.000+00:00",
        "ended_at": "2026-01-01T00:01:00.000+00:00", "source": "auto", "status": "measured", "f_star_n": 1.25,
        "f_star_protocol_n": 1.25, "verified": True, "failure_reason": None, "trials": [trial],
        "verification": {"verified": True, "f_star_n": 1.25, "f_star_protocol_n": 1.25, "reason": "held",
                         "held_lift": 1, "failed_lift": None, "ended": None, "lifts": [lift]},
    }


def _teleop_session() -> dict[str, Any]:
    """A teleoperated session as teleop wrote it before the models."""
    trial = {"index": 1, "status": "held", "force_n": 2.0, "slip_events": 0, "tightenings": 0,
             "protocol_time_s": 5.0, "wall_time_s": 5.5, "reason": None, "target_force_n": 2.0,
             "start_force_n": 1.9, "peak_force_n": 2.1, "slip_at_mm": None, "lift_time_s": 3.0,
             "image": "images/trial-1.png", "log": "logs/trial-1.mcap", "evidence": "held_at_f_star"}
    return {
        "object": {"id": "egg"}, "protocol": {"version": "2"}, "rig": {"name": "sim"}, "seed": 0,
        "started_at": "2026-01-01T00:00:00Z", "ended_at": "2026-01-01T00:00:09Z", "source": "teleop",
        "status": "measured", "f_star_n": 2.0, "failure_reason": None, "note": "", "trials": [trial],
        "teleop": {"evidence": {"held_trial": 1, "failed_trial": None, "text": "minimum"}, "rule": "the rule",
                   "input": "lines", "operator_commands": 4, "params": {"force_step_n": 0.25}, "fault": None},
    }


def _imported_session() -> dict[str, Any]:
    """An imported session as the import wrote it before the models."""
    return {
        "object": {"id": "cup", "name": "Cup", "category": "unknown", "mass_g": 80.0, "description": ""},
        "protocol": {"version": "unknown", "imported_from": "expforce-csv"}, "rig": {"name": "unknown"}, "seed": 0,
        "started_at": "2026-01-01T00:00:00.000+00:00", "ended_at": "2026-01-01T00:00:00.000+00:00",
        "source": "imported", "status": "measured", "f_star_n": 3.5, "failure_reason": None, "trials": [],
        "image": None,
        "imported_from": {"format": "expforce-csv", "file": "/data/pool.csv", "sha256": "ab" * 32, "line": 2,
                          "object": "Cup", "image": None, "catalog_match": None},
    }


@pytest.mark.parametrize("written", [_auto_session(), _teleop_session(), _imported_session()])
def test_a_record_reads_and_writes_back_the_same_json_text(written: dict[str, Any]) -> None:
    before = json.dumps({**_POOL_KEYS, **written}, indent=2, allow_nan=False) + "\n"
    session = Session.model_validate(json.loads(json.dumps(written)))
    assert record_json(session, _POOL_KEYS) == before
    assert session.status is SessionStatus.MEASURED


def test_a_record_built_from_fields_writes_only_the_fields_set() -> None:
    trial = Trial(index=1, status="measured", force_n=1.0, slip_events=0, tightenings=0, protocol_time_s=1.0,
                  reason=None, image=None, log="logs/trial-1.mcap")
    assert list(trial.stored()) == ["index", "status", "force_n", "slip_events", "tightenings", "protocol_time_s",
                                    "reason", "image", "log"]


def test_a_bad_value_is_one_line_naming_where_and_the_field() -> None:
    with pytest.raises(PoolError, match=r"^here: trials\[0\]\.slip_events = 'two': must be a valid integer$"):
        Session.of("here", **{**_auto_session(), "trials": [{**_auto_session()["trials"][0], "slip_events": "two"}]})
    with pytest.raises(PoolError, match=r"^here: unknown field 'colour'"):
        Session.of("here", **_auto_session(), colour="red")


def _weighed_session() -> dict[str, Any]:
    """An automatic session weighed on the arm: the mass fields after the keys an older session has."""
    session = _auto_session()
    session["trials"] = [{**session["trials"][0], "mass_g_measured": 603.2, "mass_below_resolution": False}]
    return {**session, "mass_g_measured": 603.2, "mass_resolution_g": 1.0197, "mass_below_resolution": False}


def test_a_weighed_session_writes_its_mass_fields_last_and_reads_them_back() -> None:
    written = _weighed_session()
    before = json.dumps({**_POOL_KEYS, **written}, indent=2, allow_nan=False) + "\n"
    session = Session.model_validate(json.loads(json.dumps(written)))
    assert record_json(session, _POOL_KEYS) == before
    assert (session.mass_g_measured, session.mass_below_resolution) == (603.2, False)
    assert session.trials[0].mass_g_measured == 603.2
    assert Session.model_validate(_auto_session()).mass_g_measured is None  # a session from before reads as unweighed


def test_a_weighed_mass_out_of_range_is_refused() -> None:
    with pytest.raises(PoolError, match=r"mass_g_measured = -1\.0"):
        Session.of("here", **{**_weighed_session(), "mass_g_measured": -1.0})
