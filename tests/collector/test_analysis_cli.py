"""`collect report`, `collect log plot` and `collect evaluate` through typer, on an app that registers them the way
the `collect` app does: exit codes, one-line errors, the figures and tables they write."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from forcepool.collector.cli.analysis import evaluate_command, log_app, report_command
from forcepool.datasets.evaluation import SCORE_COLUMNS
from forcepool.datasets.import_pool import import_expforce_csv
from forcepool.datasets.pool import Pool
from forcepool.datasets.trial_log import TrialLogWriter

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, no_args_is_help=True)
app.command("report")(report_command)
app.add_typer(log_app, name="log")
app.command("evaluate")(evaluate_command)

runner = CliRunner()

OBJECTS = [  # id, category, mass_g, F* (N), description
    ("egg", "fragile-light", 60.0, 1.5, "A raw chicken egg with a smooth, brittle shell."),
    ("paper_cup", "fragile-light", 8.0, 0.5, "An empty disposable paper cup."),
    ("wine_glass", "fragile-heavy", 160.0, 4.5, "A stemmed glass for wine."),
    ("sugar_box", "cuboid", 514.0, 8.75, "A cardboard box of sugar, tall and thin."),
    ("cracker_box", "cuboid", 411.0, 7.0, "A cardboard box of crackers."),
    ("mug", "cylinder", 118.0, 2.75, "A ceramic mug with a handle."),
    ("mustard", "bottle", 603.0, 8.75, "A plastic mustard bottle."),
    ("banana", "odd", 66.0, 1.25, "A curved yellow banana."),
]


def write_log(path: Path, object_id: str = "egg", seconds: float = 4.0) -> Path:
    """A trial log shaped like the collector's: close, lift with a slip and a tightening, settle."""
    metadata = {"protocol": {"version": "1"}, "object": {"id": object_id, "name": object_id},
                "rig": {"name": "test"}, "trial": {"index": 1, "seed": 0}}
    with TrialLogWriter(path, 0, metadata) as log:
        log.event(0.0, "transition", "start -> closing", state_from=None, state_to="closing")
        log.event(1.0, "transition", "closing -> lifting", state_from="closing", state_to="lifting")
        log.event(1.5, "slip", "slip 1 at 0.3 N", force_n=0.3)
        log.event(1.5, "tighten", "tighten to 48 mm", gap_mm=48.0, tightenings=1)
        log.event(3.5, "outcome", "trial force 0.6 N after 1 slip events", outcome="measured", force_n=0.6)
        steps = int(seconds / 0.01)
        for i in range(steps):
            t_s = i * 0.01
            force_n = 0.0 if t_s < 0.8 else 0.3 if t_s < 1.5 else 0.6
            log.tactile(t_s, t_s, (force_n / 2, force_n / 2), 1.45 <= t_s < 1.5)
            log.gripper_state(t_s, 50.0 if t_s < 1.5 else 48.0, 50.0 if t_s < 1.5 else 48.0)
            log.arm_state(t_s, max(0.0, (t_s - 1.0) * 5.0))
    return path


def make_pool(root: Path, objects: list[tuple[str, str, float, float, str]] = OBJECTS) -> Path:
    """A pool of measured objects (three trials each, within 0.25 N of F*) and one that needs teleoperation."""
    pool = Pool(root)
    for object_id, category, mass_g, f_star_n, description in [*objects, ("drill", "odd", 1384.0, None, "A drill.")]:
        with pool.begin_session(object_id) as builder:
            forces = [None] if f_star_n is None else [f_star_n - 0.2, f_star_n - 0.1, f_star_n - 0.05]
            trials = [{"index": i, "status": "measured" if f is not None else "force_limit", "force_n": f,
                       "slip_events": 1, "tightenings": 1, "protocol_time_s": 12.0, "image": None,
                       "log": write_log(builder.log_path(i), object_id, seconds=0.1), "reason": None}
                      for i, f in enumerate(forces, start=1)]
            builder.commit({
                "object": {"id": object_id, "name": object_id.replace("_", " "), "category": category,
                           "mass_g": mass_g, "description": description},
                "protocol": {"version": "1"}, "rig": {"name": "test"}, "seed": 0,
                "started_at": "2026-01-01T00:00:00Z", "ended_at": "2026-01-01T00:01:00Z", "source": "auto",
                "status": "measured" if f_star_n is not None else "needs_teleop", "f_star_n": f_star_n,
                "failure_reason": None if f_star_n is not None else "trial 1: force_limit", "trials": trials})
    return Path(root)


@pytest.fixture(scope="module")
def pool_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_pool(tmp_path_factory.mktemp("analysis") / "pool")


def assert_valid_png(path: Path, min_bytes: int = 10_000) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", path
    width, height = struct.unpack(">II", data[16:24])
    assert width >= 600 and height >= 300 and len(data) > min_bytes, (path, width, height, len(data))


def one_error_line(result: object) -> str:
    """The single line an expected failure prints (on stderr), checked to be one line with no traceback."""
    lines = result.stderr.strip().splitlines()  # type: ignore[attr-defined]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr  # type: ignore[attr-defined]
    assert "Traceback" not in result.output  # type: ignore[attr-defined]
    return lines[0]


# -- collect report -----------------------------------------------------------------------------------------------
def test_report_writes_figures_and_prints_the_table(pool_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    result = runner.invoke(app, ["report", "--pool", str(pool_dir), "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in ("f_star_vs_mass", "f_star_per_category", "trial_force_spread"):
        assert_valid_png(out / f"{name}.png")
        assert f"wrote {out / name}.png" in result.stdout
    assert "fragile-light" in result.stdout and "0.50-1.50" in result.stdout
    table = pd.read_csv(out / "categories.csv")
    assert table.set_index("category").loc["odd", ["objects", "measured", "failures", "pending"]].tolist() == [
        2, 1, 1, 1]
    assert "| all | 9 | 8 |" in (out / "summary.md").read_text()


def test_report_json(pool_dir: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["report", "--pool", str(pool_dir), "--out", str(tmp_path / "r"), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert set(data["figures"]) == {"f_star_vs_mass", "f_star_per_category", "trial_force_spread"}
    assert data["categories"][-1]["category"] == "all" and data["categories"][-1]["objects"] == 9


def test_report_errors(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["report", "--pool", str(tmp_path / "empty"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 5
    assert "the pool is empty" in one_error_line(result)
    result = runner.invoke(app, ["report", "--pool", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 5 and "no pool here" in one_error_line(result)
    assert runner.invoke(app, ["report", "--pool", str(tmp_path / "empty")]).exit_code == 2  # --out is required


# -- collect log plot ---------------------------------------------------------------------------------------------
def test_log_plot(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = write_log(tmp_path / "trial-1.mcap")
    out = tmp_path / "plots" / "egg.png"
    result = runner.invoke(app, ["log", "plot", str(log), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert_valid_png(out, min_bytes=30_000)
    assert f"wrote {out}" in result.stdout
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["log", "plot", str(log)])
    assert result.exit_code == 0, result.output
    assert_valid_png(tmp_path / "egg-trial-1.png", min_bytes=30_000)


def test_log_plot_errors(tmp_path: Path) -> None:
    result = runner.invoke(app, ["log", "plot", str(tmp_path / "nothing.mcap")])
    assert result.exit_code == 2 and "no such trial log" in one_error_line(result)
    text = tmp_path / "not.mcap"
    text.write_text("hello\n")
    result = runner.invoke(app, ["log", "plot", str(text)])
    assert result.exit_code == 2 and "not an MCAP file" in one_error_line(result)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    result = runner.invoke(app, ["log", "plot", str(broken)])
    assert result.exit_code == 5 and "broken.mcap" in one_error_line(result)
    assert runner.invoke(app, ["log", "plot"]).exit_code == 2


# -- collect evaluate ---------------------------------------------------------------------------------------------
def test_evaluate_predictions_prints_and_writes_the_table(pool_dir: Path, tmp_path: Path) -> None:
    predictions = tmp_path / "predictions.csv"
    predictions.write_text("id,predicted_force_n\n" + "".join(f"{o[0]},{o[3] + 0.5}\n" for o in OBJECTS))
    out = tmp_path / "scores.csv"
    result = runner.invoke(app, ["evaluate", "--predictions", str(predictions), "--pool", str(pool_dir),
                                 "--csv", str(out)])
    assert result.exit_code == 0, result.output
    assert "Appropriate" in result.stdout and "cuboid" in result.stdout
    scores = pd.read_csv(out)
    assert list(scores.columns) == SCORE_COLUMNS
    overall = scores.iloc[0]
    assert overall["category"] == "all" and overall["n"] == 8
    assert overall["mae_n"] == pytest.approx(0.5) and overall["rmse_n"] == pytest.approx(0.5)
    # +0.5 N is appropriate except for the paper cup (F* 0.5 N: 1.0 N is 2 F*, still within 3 F*)
    assert overall["appropriate_pct"] == 100.0
    assert list(scores["category"]) == ["all", "fragile-light", "fragile-heavy", "cuboid", "cylinder", "bottle",
                                         "odd"]


def test_evaluate_predictions_errors_name_the_line(pool_dir: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("id,predicted_force_n\negg,1.5\nmug,a lot\n")
    result = runner.invoke(app, ["evaluate", "--predictions", str(bad), "--pool", str(pool_dir)])
    assert result.exit_code == 2
    assert f"{bad}:3: predicted_force_n 'a lot' of 'mug' is not a number" in one_error_line(result)
    unknown = tmp_path / "unknown.csv"
    unknown.write_text("id,predicted_force_n\n" + "".join(f"{o[0]},1\n" for o in OBJECTS) + "drill,9\n")
    result = runner.invoke(app, ["evaluate", "--predictions", str(unknown), "--pool", str(pool_dir)])
    assert result.exit_code == 2 and f"{unknown}:10: 'drill' is not a measured object" in one_error_line(result)
    missing = tmp_path / "missing.csv"
    missing.write_text("id,predicted_force_n\negg,1\n")
    result = runner.invoke(app, ["evaluate", "--predictions", str(missing), "--pool", str(pool_dir)])
    assert result.exit_code == 2 and "no prediction for 7 measured object(s)" in one_error_line(result)
    result = runner.invoke(app, ["evaluate", "--predictions", str(tmp_path / "none.csv"), "--pool", str(pool_dir)])
    assert result.exit_code == 2 and "no such predictions file" in one_error_line(result)


def test_evaluate_needs_exactly_one_of_predictions_and_baseline(pool_dir: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["evaluate", "--pool", str(pool_dir)])
    assert result.exit_code == 2 and "either --predictions FILE or --baseline NAME" in one_error_line(result)
    result = runner.invoke(app, ["evaluate", "--pool", str(pool_dir), "--baseline", "median", "--predictions",
                                 str(tmp_path / "p.csv")])
    assert result.exit_code == 2 and "either --predictions" in one_error_line(result)


def test_evaluate_baselines(pool_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "baselines.csv"
    args = ["evaluate", "--baseline", "all", "--folds", "4", "--k", "3", "--seed", "2", "--pool", str(pool_dir)]
    result = runner.invoke(app, [*args, "--csv", str(out)])
    assert result.exit_code == 0, result.output
    methods = ["median", "exp-force-avg", "random-exp", "mass-regression", "mass-knn"]
    for method in methods:
        assert method in result.stdout
    scores = pd.read_csv(out)
    assert list(scores["method"]) == methods
    assert (scores["n"] == 8).all() and (scores["category"] == "all").all()
    again = runner.invoke(app, [*args, "--json"])
    assert again.exit_code == 0, again.output
    rows = json.loads(again.stdout)["scores"]
    assert [round(r["mae_n"], 4) for r in rows] == [round(v, 4) for v in scores["mae_n"]]  # same seed, same scores
    per_category = runner.invoke(app, [*args, "--per-category"])
    assert per_category.exit_code == 0 and "median per category" in per_category.stdout


def test_evaluate_baseline_errors(pool_dir: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["evaluate", "--baseline", "oracle", "--pool", str(pool_dir)])
    assert result.exit_code == 2 and "unknown baseline 'oracle'" in one_error_line(result)
    result = runner.invoke(app, ["evaluate", "--baseline", "median", "--folds", "20", "--pool", str(pool_dir)])
    assert result.exit_code == 2 and "--folds 20 needs at least 20 objects" in one_error_line(result)
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["evaluate", "--baseline", "median", "--pool", str(tmp_path / "empty")])
    assert result.exit_code == 5 and "no measured objects" in one_error_line(result)


def test_an_imported_expforce_csv_is_scored_by_mass_regression(tmp_path: Path) -> None:
    """The issue's check: import a pool in the published layout, then `collect evaluate --baseline mass-regression
    --folds 5` prints the MAE table."""
    rows = ["Object,Image,Mass,Gripping Force"]
    for i, mass_g in enumerate([5, 20, 45, 80, 120, 180, 260, 350, 500, 700, 950, 1200]):
        rows.append(f"gadget {i},,{mass_g},{0.25 * max(1, round(0.06 * mass_g ** 0.75 / 0.25)):.2f}")
    published = tmp_path / "expforce.csv"
    published.write_text("\n".join(rows) + "\n")
    import_expforce_csv(tmp_path / "pool", published)
    result = runner.invoke(app, ["evaluate", "--baseline", "mass-regression", "--folds", "5", "--pool",
                                 str(tmp_path / "pool"), "--csv", str(tmp_path / "scores.csv")])
    assert result.exit_code == 0, result.output
    assert "mass-regression" in result.stdout and "MAE" in result.stdout
    [row] = pd.read_csv(tmp_path / "scores.csv").to_dict(orient="records")
    assert row["n"] == 12 and row["mae_n"] < 0.2  # F* is a power law of mass rounded to 0.25 N
