"""``collect calibrate``: fit device calibrations. One command so far, ``fingers``.

``collect calibrate fingers --port URL --loads-n 0,0.25,0.5,1,1.5,2,2.5,3 --out FILE [--seconds 2]`` zeroes the
FORTE fingers with nothing on them, then for each finger and each load asks the operator to place that load on that
finger and press Enter, records the mean of its baseline-subtracted channels over ``--seconds``, fits the per-finger
linear model (:func:`forcepool.drivers.finger_calibration.fit_calibration`), saves it atomically and prints the
in-sample and the leave-one-out RMSE per finger. A fit needs eight or more readings per finger at three or more
loads (a load may be repeated).

``collect calibrate fingers --from-csv FILE --out FILE`` fits offline from recorded readings, a CSV file with the
columns ``finger,load_n,ch1,ch2,ch3`` (finger "left" or "right"; the finger's own three channels).

Every expected failure is one line on standard error and the error type's exit code (2 bad input, 4 device).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import typer

from forcepool.collector.cli.support import err_console, exits_cleanly, out_console
from forcepool.datasets.csv_rows import read_csv_table
from forcepool.drivers.finger_calibration import (
    FINGERS,
    MIN_LOAD_LEVELS,
    MIN_READINGS,
    CalibrationSample,
    FingerCalibration,
    fit_calibration,
    record_mean_channels,
)
from forcepool.protocols.errors import ConfigurationError

calibrate_app = typer.Typer(
    help="Calibrate devices: fit the finger force calibration against known loads.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@calibrate_app.callback()
def _calibrate() -> None:
    """Calibrate devices: fit the finger force calibration against known loads."""
    # A callback keeps ``fingers`` a subcommand even while it is the only one (typer would otherwise collapse it).


_err = err_console
_out = out_console

CSV_COLUMNS = ("finger", "load_n", "ch1", "ch2", "ch3")


def _wait_for_enter(message: str) -> None:
    """Show ``message`` and wait for Enter (tests replace this)."""
    typer.prompt(message, default="", show_default=False, prompt_suffix=" ")


def parse_loads(text: str) -> list[float]:
    """``"0,0.25,0.5,1,1.5,2,2.5,3"`` as newtons, none negative: each is placed on each finger in turn, so they
    must be enough for a fit (see :func:`forcepool.drivers.finger_calibration.fit_finger`); repeats are allowed."""
    try:
        loads = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigurationError(f"--loads-n must be numbers separated by commas (N), got {text!r}") from None
    if any(not math.isfinite(load) or load < 0 for load in loads):
        raise ConfigurationError(f"--loads-n must be loads of 0 N or more, got {text!r}")
    if len(loads) < MIN_READINGS or len(set(loads)) < MIN_LOAD_LEVELS:
        raise ConfigurationError(f"--loads-n needs at least {MIN_READINGS} loads, {MIN_LOAD_LEVELS} or more of "
                                 f"them different (repeat loads for more readings), got {text!r}")
    return loads


def read_csv_samples(path: Path) -> list[CalibrationSample]:
    """Calibration readings from a CSV file with the columns finger,load_n,ch1,ch2,ch3."""
    _header, rows = read_csv_table(Path(path), CSV_COLUMNS, "readings file")
    samples = []
    for line, _cells, row in rows:
        finger = row.get("finger", "").strip().lower()  # a column a short row lacks reads as empty
        if finger not in FINGERS:
            raise ConfigurationError(f"{path}, line {line}: finger must be left or right, got {finger!r}")
        try:
            load_n = float(row.get("load_n", ""))
            channels = (float(row.get("ch1", "")), float(row.get("ch2", "")), float(row.get("ch3", "")))
        except ValueError:
            raise ConfigurationError(f"{path}, line {line}: load_n and ch1..ch3 must be numbers") from None
        if not all(math.isfinite(v) for v in (load_n, *channels)):
            raise ConfigurationError(f"{path}, line {line}: load_n and ch1..ch3 must be finite numbers")
        samples.append(CalibrationSample(finger=finger, channels=channels, load_n=load_n))
    if not samples:
        raise ConfigurationError(f"{path}: no readings")
    return samples


def record_samples(port: str, loads_n: list[float], seconds: float, baud: int) -> list[CalibrationSample]:
    """The interactive session on live FORTE fingers: zero, then each finger under each load."""
    from forcepool.drivers.forte import open_forte_fingers

    fingers = open_forte_fingers(port=port, baud=baud, calibration=FingerCalibration.uncalibrated())
    samples: list[CalibrationSample] = []
    try:
        _wait_for_enter("Take every load off both fingers (fingers open and free), then press Enter")
        record_mean_channels(fingers, max(seconds, fingers.pipeline.settings.zero_window_s))
        fingers.zero()
        for finger in FINGERS:
            first = 0 if finger == "left" else 3
            for load_n in loads_n:
                _wait_for_enter(f"Place {load_n:g} N on the {finger} finger (nothing on the other), then press Enter")
                channels = record_mean_channels(fingers, seconds)
                mine = channels[first : first + 3]
                samples.append(CalibrationSample(finger=finger, channels=tuple(mine), load_n=load_n))  # type: ignore[arg-type]
                _out.print(f"  {finger} {load_n:g} N: " + ", ".join(f"{v:.5f}" for v in mine), highlight=False)
    finally:
        fingers.shutdown()
    return samples


@calibrate_app.command("fingers")
@exits_cleanly
def fingers_command(
    out: Path = typer.Option(..., "--out", help="Where to write the calibration file (JSON)."),
    port: Optional[str] = typer.Option(
        None, "--port", help="The FORTE board's port (a pyserial URL; /dev/serial/by-id/... recommended)."
    ),
    loads_n: str = typer.Option("0,0.25,0.5,1,1.5,2,2.5,3", "--loads-n",
                                help=f"The known loads in N, separated by commas: {MIN_READINGS} or more, "
                                     f"{MIN_LOAD_LEVELS} or more different (repeats allowed)."),
    seconds: float = typer.Option(2.0, "--seconds", help="How long to record each load, in s."),
    from_csv: Optional[Path] = typer.Option(
        None, "--from-csv", help="Fit offline from recorded readings (columns finger,load_n,ch1,ch2,ch3)."
    ),
    baud: int = typer.Option(2_000_000, "--baud", help="The port's nominal baud rate."),
) -> None:
    """Fit the FORTE fingers' force calibration: interactively on the live sensor, or from a CSV of readings."""
    if (port is None) == (from_csv is None):
        raise ConfigurationError("give either --port (record live) or --from-csv FILE (fit offline)")
    if from_csv is not None:
        samples = read_csv_samples(from_csv)
        source = f"collect calibrate fingers --from-csv {from_csv}"
    else:
        if not (math.isfinite(seconds) and seconds > 0):
            raise ConfigurationError(f"--seconds must be positive, got {seconds}")
        samples = record_samples(str(port), parse_loads(loads_n), seconds, baud)
        source = f"collect calibrate fingers --port {port} --loads-n {loads_n} --seconds {seconds:g}"
    calibration = fit_calibration(samples, source=source)
    path = calibration.save(out)
    for name in FINGERS:
        model = getattr(calibration, name)
        _out.print(f"{name}: RMSE {model.rmse_n:.3f} N, leave-one-out {model.loo_rmse_n:.3f} N, over "
                   f"{model.samples} readings", highlight=False)
    _out.print(f"wrote {path}", highlight=False)
