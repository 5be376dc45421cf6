"""benchmarks/readme_figures.py: the README's benchmark figures are rewritten from what the benchmarks print, in
their marked blocks only, and an output it cannot read changes nothing."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "readme_figures.py"

# What each benchmark printed on the reference machine on 2026-12-17, in the exact layout of its print statements
# today (campaign_speed now prints CPU for the in-process run; pool_scale a first `pool list` that writes the index).
OUTPUTS = {
    "campaign_speed": (
        "campaign: mustard, 3 trials, 33012 physics steps, 66.0 s simulated protocol time (median of 3 runs)\n"
        "collect run, whole command:       6.88 s wall, real-time factor   9.6x  (aim >= 40x)\n"
        "campaign in process:              5.74 s CPU,  real-time factor  11.5x, 174.0 us/step\n"
        "  of which stepSimulation:        3.43 s, 104.0 us/step\n"
        "stack overhead (campaign / its stepSimulation): 1.67x  (aim <= 1.5x)\n"
        "bare stepSimulation at rest:      2.10 s,  63.6 us/step (campaign / this: 2.73x)\n"
        "start-up and exit (command - in process):  1.14 s\n"
    ),
    "catalog_speed": (
        "33 objects, 2768 s of simulated protocol time\n"
        "  run --jobs 2     wall   107.2 s  CPU   204.2 s   25.8x real time\n"
        "  serial loop      wall   219.1 s  CPU   292.2 s   12.6x real time\n"
        "  the serial loop takes 2.04x the wall time of --jobs 2\n"
        "objects whose status or F* differ: 0\n"
    ),
    "pool_scale": (
        "command                        1,000 objects            10,000 objects  CPU per object\n"
        "pool import            3.47 s CPU      55 MB    24.10 s CPU     108 MB  3.47 ms  2.41 ms\n"
        "pool list, 1st         1.77 s CPU     130 MB     8.90 s CPU     148 MB  1.77 ms  0.89 ms\n"
        "pool list              1.77 s CPU     130 MB     8.90 s CPU     148 MB  1.77 ms  0.89 ms\n"
        "pool list --json       1.61 s CPU     131 MB     6.00 s CPU     176 MB  1.61 ms  0.60 ms\n"
        "pool show              0.70 s CPU      50 MB     0.64 s CPU      50 MB  0.70 ms  0.06 ms\n"
        "export jsonl           2.86 s CPU     136 MB    14.20 s CPU     236 MB  2.86 ms  1.42 ms\n"
        "report                 4.86 s CPU     175 MB    17.00 s CPU     215 MB  4.86 ms  1.70 ms\n"
        "evaluate               2.67 s CPU     150 MB    28.20 s CPU     283 MB  2.67 ms  2.82 ms\n"
    ),
    "cli_startup": (
        "bare python               82 ms\n"
        "python -c 'import typer'   184 ms\n"
        "collect --help           264 ms  (3.2x bare python, +0.080 s over typer alone)\n"
        "collect run --help       700 ms  (8.5x bare python)\n"
    ),
}


@pytest.fixture(scope="module")
def figures() -> ModuleType:
    spec = importlib.util.spec_from_file_location("readme_figures", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_real_readme_has_one_block_per_benchmark(figures: ModuleType) -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for name in figures.RENDERERS:
        assert text.count(f"<!-- benchmark:{name} -->") == 1 and text.count(f"<!-- /benchmark:{name} -->") == 1


def test_bullets_wrap_at_the_readme_width_never_inside_code_or_a_figure(figures: ModuleType) -> None:
    for name, output in OUTPUTS.items():
        block = figures.rewrite(f"<!-- benchmark:{name} -->\n<!-- /benchmark:{name} -->", {name: output})
        for line in block.splitlines():
            assert len(line) <= figures.WIDTH or line.startswith("  |"), line
            assert line.count("`") % 2 == 0, line  # no code span cut in two
            assert not line.rstrip().endswith(tuple("0123456789")), line  # no figure cut from its unit


def test_rewriting_changes_the_blocks_and_nothing_else(figures: ModuleType, tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    before = ("# title\n\nintro\n<!-- benchmark:pool_scale -->\nold figures\n<!-- /benchmark:pool_scale -->\n"
              "after\n<!-- benchmark:cli_startup -->\nkept\n<!-- /benchmark:cli_startup -->\n")
    readme.write_text(before, encoding="utf-8")
    output = tmp_path / "pool_scale.txt"
    output.write_text(OUTPUTS["pool_scale"].replace("17.00 s CPU     215 MB", "12.30 s CPU     199 MB"),
                      encoding="utf-8")
    proc = subprocess.run([sys.executable, str(SCRIPT), f"pool_scale={output}", "--readme", str(readme)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    after = readme.read_text(encoding="utf-8")
    assert "old figures" not in after and "| `report` | 12.3 s | 199 MB |" in after
    assert "at 10,000 objects" in after and "| `pool show` | 0.6 s | 50 MB |" in after
    assert after.startswith("# title\n\nintro\n<!-- benchmark:pool_scale -->\n")
    assert after.endswith("<!-- /benchmark:pool_scale -->\nafter\n<!-- benchmark:cli_startup -->\nkept\n"
                          "<!-- /benchmark:cli_startup -->\n")  # a benchmark not given keeps its figures
    again = subprocess.run([sys.executable, str(SCRIPT), f"pool_scale={output}", "--readme", str(readme)],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and readme.read_text(encoding="utf-8") == after  # the same output, the same README


def test_an_output_it_cannot_read_or_a_missing_block_changes_nothing(figures: ModuleType, tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("<!-- benchmark:campaign_speed -->\nold\n<!-- /benchmark:campaign_speed -->\n", encoding="utf-8")
    garbled = tmp_path / "campaign.txt"
    garbled.write_text(OUTPUTS["campaign_speed"].replace("stack overhead", "overhead"), encoding="utf-8")
    proc = subprocess.run([sys.executable, str(SCRIPT), f"campaign_speed={garbled}", "--readme", str(readme)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.startswith("error: campaign_speed: its output has no line matching")
    assert "old" in readme.read_text(encoding="utf-8")
    with pytest.raises(figures.FiguresError, match="exactly one block"):
        figures.rewrite("no marks here\n", {"cli_startup": OUTPUTS["cli_startup"]})
    with pytest.raises(figures.FiguresError, match="no README figures for a benchmark named 'slip_latency'"):
        figures.rewrite("", {"slip_latency": ""})
