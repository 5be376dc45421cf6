"""Every command's help as a new user reads it in an 80-column terminal or a pipe: flags show no `<bool>`, a
repeatable option shows its element type, paragraphs wrap at the terminal's width (not the source's line breaks),
the text is shown as written (no rich markup eaten), and `collect --version` prints the distribution's version."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from forcepool.collector.cli import COMMANDS, app

COLLECT = str(Path(sys.executable).with_name("collect"))
WIDTH = 80
_BOX = "│╭╮╰╯─"


def _help(*command: str) -> str:
    result = CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": str(WIDTH), "TERMINAL_WIDTH": str(WIDTH)})
    assert result.exit_code == 0, result.output
    return result.output


def _subcommands(name: str) -> list[str]:
    """The subcommands a group's help lists (its "Commands" panel), none for a single command."""
    text = _help(name)
    panel = text.partition("Commands")[2]
    return [m.group(1) for m in re.finditer(r"^│ (\w[\w-]*)\s", panel, re.MULTILINE)]


def _every_command() -> list[tuple[str, ...]]:
    commands: list[tuple[str, ...]] = []
    for name in COMMANDS:
        subs = _subcommands(name)
        commands.extend([(name, sub) for sub in subs] if subs else [(name,)])
    return commands


def _paragraph_lines(text: str) -> list[list[str]]:
    """The help's prose before the first panel, as paragraphs of wrapped lines."""
    prose = text.split("╭", 1)[0].splitlines()
    paragraphs: list[list[str]] = [[]]
    for line in prose:
        stripped = line.strip()
        if not stripped or stripped.startswith("Usage:"):
            paragraphs.append([])
        else:
            paragraphs[-1].append(line.rstrip())
    return [p for p in paragraphs if p]


@pytest.fixture(scope="module")
def helps() -> dict[tuple[str, ...], str]:
    return {command: _help(*command) for command in _every_command()}


def test_the_command_list_is_complete(helps: dict[tuple[str, ...], str]) -> None:
    assert ("run",) in helps and ("pool", "import") in helps and ("pool", "show") in helps
    assert ("objects", "list") in helps and len(helps) > len(COMMANDS)


def test_flags_show_no_value_type_and_repeatable_options_their_element(helps: dict[tuple[str, ...], str]) -> None:
    for command, text in helps.items():
        assert "<bool>" not in text, command
        assert "list[" not in text, command
    run_help = helps[("run",)]
    assert re.search(r"│ --catalog\s+<path>\s", run_help)
    assert re.search(r"│ --json\s+Print JSON", run_help)  # no type between the flag and its help
    assert re.search(r"│ --jobs\s+<int range>", run_help)  # options that take a value keep theirs


def test_paragraphs_wrap_at_the_terminal_width_not_the_source_lines(helps: dict[tuple[str, ...], str]) -> None:
    for command, text in helps.items():
        for paragraph in _paragraph_lines(text):
            for line, following in zip(paragraph, paragraph[1:], strict=False):
                next_word = following.split()[0]
                # A line is broken only where the next word would not have fitted on it.
                assert len(line) + 1 + len(next_word) > WIDTH - 2, (command, line, following)


def test_help_text_is_shown_as_written(helps: dict[tuple[str, ...], str]) -> None:
    assert "'forcepool[ray]'" in helps[("run",)]  # rich markup would have eaten "[ray]"


def test_top_level_help_wraps_with_its_indent_and_lists_version() -> None:
    proc = subprocess.run([COLLECT, "--help"], capture_output=True, text=True, timeout=60,
                          env={"PATH": "/usr/bin:/bin", "COLUMNS": str(WIDTH)})
    assert proc.returncode == 0, proc.stderr
    prose = proc.stdout.split("╭", 1)[0]
    assert all(line.startswith(" ") for line in prose.splitlines() if line.strip())
    assert "--version" in proc.stdout and "needs teleoperation" in " ".join(prose.split())


def test_version_prints_the_distribution_version() -> None:
    proc = subprocess.run([COLLECT, "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"collect (forcepool) {importlib.metadata.version('forcepool')}"
