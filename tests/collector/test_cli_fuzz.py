"""A hypothesis fuzz of the command line: random protocol, catalog, rig and CSV files and random flags.

Whatever the values, every command ends with one of the documented exit codes (0 ok, 2 bad input, 3 needs
teleoperation, 4 device fault, 5 pool error), never a traceback or exit 1 (a bug), and the pool it leaves is
consistent for ``collect pool check``. The examples are derandomised so that CI runs the same cases every time;
values that are valid stay near the defaults so that a valid campaign takes seconds, not minutes.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from forcepool.collector.cli import app
from forcepool.collector.params import PARAMETER_RANGES, ProtocolParams
from forcepool.datasets.pool_check import check_pool
from forcepool.sim.settings import SETTING_RANGES

DOCUMENTED_EXITS = {0, 2, 3, 4, 5}
_DEFAULTS = ProtocolParams()
runner = CliRunner()

# Values no field should accept (or, where one happens to, must handle): wrong types, non-finite and absurd numbers.
hostile = st.one_of(
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 0.0, -1.0, 1e-300]),
    st.integers(-(2**63), 2**63),
    st.booleans(),
    st.text(max_size=6),
    st.lists(st.floats(-10, 10), max_size=3),
)


def _near(default: float, low: float, high: float) -> st.SearchStrategy[float]:
    """A valid value within a factor of two of the default, kept inside [low, high]."""
    return st.floats(0.5, 2.0).map(lambda factor: min(max(round(default * factor, 4), low), high))


def _protocol_value(name: str, valid: bool) -> st.SearchStrategy[Any]:
    if name == "trials":
        return st.sampled_from([1, 2]) if valid else st.one_of(st.sampled_from([0, -1, 101]), hostile)
    if name == "verify":
        return st.booleans() if valid else hostile
    if name == "aggregate":
        return st.sampled_from(["median", "mean"]) if valid else st.one_of(st.sampled_from(["max", ""]), hostile)
    low, high, _exclusive = PARAMETER_RANGES[name]
    if valid:
        return _near(float(getattr(_DEFAULTS, name)), low, high)
    return st.one_of(st.sampled_from([low - 1.0, high * 10 + 1.0, low, high]), hostile)


_FIELDS = sorted([*PARAMETER_RANGES, "trials", "verify", "aggregate"])
# The fields whose valid values still make a campaign long (a slow lift, a long hold) keep their defaults when valid.
_SLOW_FIELDS = {"lift_speed_mm_s", "lift_height_mm", "verify_hold_s", "settle_time_s", "hold_settle_s",
                "close_speed_mm_s", "zero_duration_s", "max_extra_lift_mm", "set_down_speed_mm_s"}


@st.composite
def protocols(draw: st.DrawFn, valid: bool) -> dict[str, Any]:
    """A protocol table of up to four fields, all valid, or with one of them hostile."""
    names = draw(st.lists(st.sampled_from([n for n in _FIELDS if n not in _SLOW_FIELDS]), max_size=3, unique=True))
    table = {name: draw(_protocol_value(name, True)) for name in names}
    if not valid:
        name = draw(st.sampled_from(_FIELDS))
        table[name] = draw(_protocol_value(name, False))
    return table


_VALID_OBJECT = {
    "id": st.just("fuzz_box"), "name": st.just("fuzz box"),
    "category": st.sampled_from(["cuboid", "odd", "fragile-light"]),
    "mass_g": st.floats(5, 300).map(lambda m: round(m, 1)), "shape": st.sampled_from(["box", "cylinder", "sphere"]),
    "size_mm": st.just([50.0, 50.0, 80.0]), "friction": st.floats(0.4, 1.2).map(lambda f: round(f, 3)),
}
_HOSTILE_OBJECT = {
    "id": st.one_of(st.text(max_size=8), hostile), "name": hostile, "category": st.one_of(st.text(max_size=5), hostile),
    "mass_g": hostile, "shape": st.one_of(st.just("cone"), hostile),
    "size_mm": st.one_of(st.lists(st.floats(-5, 500).map(lambda v: round(v, 1)), max_size=4), hostile),
    "friction": hostile,
}


@st.composite
def objects(draw: st.DrawFn, valid: bool) -> dict[str, Any]:
    """One catalog object, valid, or with one field hostile (or missing)."""
    obj = {key: draw(value) for key, value in _VALID_OBJECT.items()}
    if obj["shape"] == "cylinder":
        obj["size_mm"] = [50.0, 80.0]
    elif obj["shape"] == "sphere":
        obj["size_mm"] = [50.0]
    if not valid:
        key = draw(st.sampled_from(sorted(_HOSTILE_OBJECT)))
        if draw(st.booleans()):
            obj[key] = draw(_HOSTILE_OBJECT[key])
        else:
            del obj[key]
    return obj


_RIG_KEYS = [*sorted(SETTING_RANGES), "bogus_setting"]


@st.composite
def rig_settings(draw: st.DrawFn, valid: bool) -> dict[str, Any]:
    """The [settings] of a sim rig file: empty, or one hostile setting."""
    if valid:
        return {}
    return {draw(st.sampled_from(_RIG_KEYS)): draw(st.one_of(hostile, st.sampled_from([0.01, 0.5, 64, 2])))}


@st.composite
def run_flags(draw: st.DrawFn, valid: bool) -> dict[str, Any]:
    """The flags of collect run, valid, or with one of them hostile."""
    flags: dict[str, Any] = {"--seed": str(draw(st.integers(0, 2**16))), "--trials": draw(st.sampled_from(["1", "2"])),
                             "--force-limit-n": draw(st.sampled_from([None, "10", "8"])),
                             "verify": draw(st.sampled_from([None, "--verify", "--no-verify"])),
                             "--json": draw(st.booleans())}
    if not valid:
        flag = draw(st.sampled_from(["--seed", "--trials", "--force-limit-n"]))
        flags[flag] = draw(st.sampled_from(["-1", "0", "x", "nan", "inf", "-inf", "1e308", "1e3", str(2**70), ""]))
    return flags


csv_rows = st.lists(st.tuples(st.one_of(st.just("fuzz box"), st.just("Mustard Bottle"), st.text(max_size=8)),
                              st.one_of(st.just(""), st.text(max_size=5)),
                              st.one_of(st.floats(1, 500).map(str), st.text(max_size=5), st.just("1e300")),
                              st.one_of(st.sampled_from(["0.25", "1.5", "3.3", "-1", "nan", "1e300"]),
                                        st.text(max_size=4))),
                    max_size=4)

#: Where an example puts its hostile value. Each site gets its own examples.
FAULT_SITES = ("protocol", "catalog", "rig", "flags")
_SETTINGS = {"deadline": None, "derandomize": True, "database": None,
             "phases": (Phase.explicit, Phase.generate, Phase.shrink),
             "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large]}
_EXPORT_FORMATS = st.sampled_from(["jsonl", "expforce-csv", "imagefolder", "parquet-nonsense"])


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(value)


def _toml_table(values: dict[str, Any]) -> str:
    return "".join(f"{key} = {_toml_value(value)}\n" for key, value in values.items())


def _invoke(args: list[str]) -> int:
    result = runner.invoke(app, args)
    output = result.output + (result.stderr if result.stderr_bytes is not None else "")
    assert "Traceback" not in output, (args, output)
    assert result.exit_code in DOCUMENTED_EXITS, (args, result.exit_code, output, result.exception)
    return result.exit_code


@settings(max_examples=8, **_SETTINGS)
@given(data=st.data(), rows=csv_rows, export_format=_EXPORT_FORMATS)
def test_valid_runs_and_any_csv_give_documented_exits_and_a_consistent_pool(
        data: st.DataObject, rows: list[tuple[str, str, str, str]], export_format: str) -> None:
    _exercise("nowhere", data, rows, export_format)


@pytest.mark.parametrize("fault", FAULT_SITES)
@settings(max_examples=25, **_SETTINGS)
@given(data=st.data(), rows=csv_rows, export_format=_EXPORT_FORMATS)
def test_a_hostile_value_anywhere_gives_a_documented_exit_never_a_traceback(
        fault: str, data: st.DataObject, rows: list[tuple[str, str, str, str]], export_format: str) -> None:
    _exercise(fault, data, rows, export_format)


def _exercise(fault: str, data: st.DataObject, rows: list[tuple[str, str, str, str]], export_format: str) -> None:
    """Run collect run with one hostile input (at fault, or "nowhere"), then import, list, score, report and export
    the pool it left, and check the pool."""
    protocol = data.draw(protocols(fault != "protocol"), label="protocol")
    obj = data.draw(objects(fault != "catalog"), label="object")
    rig = data.draw(rig_settings(fault != "rig"), label="rig settings")
    flags = data.draw(run_flags(fault != "flags"), label="flags")
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        pool = work / "pool"
        (work / "protocol.toml").write_text(_toml_table(protocol), encoding="utf-8")
        (work / "catalog.toml").write_text("[[object]]\n" + _toml_table(obj), encoding="utf-8")
        (work / "rig.toml").write_text('rig = "sim"\n[settings]\n' + _toml_table(rig), encoding="utf-8")
        (work / "pool.csv").write_text("Object,Image,Mass,Gripping Force\n"
                                       + "".join(",".join(row) + "\n" for row in rows), encoding="utf-8")
        object_id = obj.get("id") if isinstance(obj.get("id"), str) and obj.get("id") else "fuzz_box"
        args = ["run", "--object", object_id, "--catalog", str(work / "catalog.toml"), "--pool", str(pool),
                "--protocol", str(work / "protocol.toml"), "--rig", str(work / "rig.toml"),
                "--seed", flags["--seed"], "--trials", flags["--trials"]]
        if flags["--force-limit-n"] is not None:
            args += ["--force-limit-n", flags["--force-limit-n"]]
        if flags["verify"] is not None:
            args.append(flags["verify"])
        if flags["--json"]:
            args.append("--json")
        event(f"collect run, fault in {fault}: exit {_invoke(args)}")
        _invoke(["pool", "import", str(work / "pool.csv"), "--format", "expforce-csv", "--pool", str(pool),
                 "--skip-bad"])
        for command in (["pool", "list"], ["pool", "pending"], ["evaluate", "--baseline", "all"],
                        ["report", "--out", str(work / "report")]):
            _invoke([*command, "--pool", str(pool)])
        _invoke(["export", "--format", export_format, "--out", str(work / "export"), "--pool", str(pool)])
        if pool.exists():
            assert check_pool(pool) == [], "the commands left the pool inconsistent"
