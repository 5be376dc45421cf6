"""Rewrite the README's benchmark figures from what the benchmarks print, so that the figures there are the last
ones measured, never typed by hand.

Each figure lives in README.md between ``<!-- benchmark:NAME -->`` and ``<!-- /benchmark:NAME -->``, NAME being
the benchmark's script (campaign_speed, catalog_speed, pool_scale, cli_startup). Give the printed output of one or
more benchmarks; only their blocks are rewritten, the rest of the README is left byte for byte:

    python benchmarks/pool_scale.py > pool_scale.txt
    python benchmarks/readme_figures.py pool_scale=pool_scale.txt

or let it run them (slow: the catalog takes minutes) and rewrite the README at once:

    python benchmarks/readme_figures.py --run campaign_speed cli_startup

An output the parser does not recognise, or a README without the block, stops it with one line and writes nothing.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: The README's line width.
WIDTH = 118


class FiguresError(Exception):
    """A benchmark output that cannot be read, or a README without the block to rewrite."""


def _find(pattern: str, text: str, benchmark: str) -> re.Match[str]:
    match = re.search(pattern, text, re.MULTILINE)
    if match is None:
        raise FiguresError(f"{benchmark}: its output has no line matching {pattern!r} (did its printing change?)")
    return match


def _number(value: str) -> float:
    return float(value.replace(",", ""))


def campaign_speed(text: str) -> str:
    """The mustard campaign: the whole command's time and real-time factor, the cost per step, the overhead."""
    head = _find(r"^campaign: (\S+), (\d+) trials, (\d+) physics steps, ([\d.]+) s simulated protocol time", text,
                 "campaign_speed")
    command = _find(r"^collect run, whole command:\s+([\d.]+) s wall, real-time factor\s+([\d.]+)x", text,
                    "campaign_speed")
    in_process = _find(r"^campaign in process:.*?([\d.]+) us/step", text, "campaign_speed")
    stepping = _find(r"^  of which stepSimulation:.*?([\d.]+) us/step", text, "campaign_speed")
    overhead = _find(r"^stack overhead \(campaign / its stepSimulation\):\s+([\d.]+)x", text, "campaign_speed")
    return (f"- The {head.group(1)} campaign ({head.group(2)} trials and the verification lifts, "
            f"{_number(head.group(4)):.0f} s of protocol time): the whole `collect run` takes "
            f"{_number(command.group(1)):.1f} s, {_number(command.group(2)):.1f}x real time. In process it costs "
            f"{_number(in_process.group(1)):.0f} us per step, {_number(stepping.group(1)):.0f} us of it "
            f"`stepSimulation`, so the stack's overhead is {_number(overhead.group(1)):.2f}x its own stepping "
            "(`python benchmarks/campaign_speed.py`).")


def catalog_speed(text: str) -> str:
    """The whole catalog with --jobs against a shell loop, and whether any F* differs."""
    head = _find(r"^(\d+) objects, ([\d,.]+) s of simulated protocol time", text, "catalog_speed")
    jobs = _find(r"^  run --jobs (\d+)\s+wall\s+([\d.]+) s\s+CPU\s+([\d.]+) s\s+([\d.]+)x real time", text,
                 "catalog_speed")
    loop = _find(r"^  serial loop\s+wall\s+([\d.]+) s\s+CPU\s+([\d.]+) s\s+([\d.]+)x real time", text,
                 "catalog_speed")
    ratio = _find(r"^  the serial loop takes ([\d.]+)x the wall time", text, "catalog_speed")
    differ = int(_find(r"^objects whose status or F\* differ: (\d+)", text, "catalog_speed").group(1))
    same = "the same status and F\\* for every object" if differ == 0 else f"{differ} object(s) differing"
    return (f"- The {head.group(1)}-object catalog ({_number(head.group(2)):,.0f} s of protocol time): "
            f"`collect run --all --jobs {jobs.group(1)}` takes {_number(jobs.group(2)):.0f} s "
            f"({_number(jobs.group(4)):.1f}x real time, {_number(jobs.group(3)):.0f} s of CPU) against "
            f"{_number(loop.group(1)):.0f} s ({_number(loop.group(3)):.1f}x) for a shell loop of one `collect run` "
            f"per object, {_number(ratio.group(1)):.2f}x faster, with {same} (`python benchmarks/catalog_speed.py`).")


def pool_scale(text: str) -> str:
    """Each data-side command's CPU and peak memory at the largest pool measured."""
    header = _find(r"^command\s+(.*?)\s+CPU per object$", text, "pool_scale")
    sizes = [int(_number(size)) for size in re.findall(r"([\d,]+) objects", header.group(1))]
    if not sizes:
        raise FiguresError("pool_scale: its header names no pool size")
    rows = re.findall(r"^(\S.*?)\s{2,}((?:\s*[\d.]+ s CPU\s+\d+ MB)+)\s+[\d.]+ ms", text, re.MULTILINE)
    if not rows:
        raise FiguresError("pool_scale: its output has no command rows")
    lines = [f"- The data side (`python benchmarks/pool_scale.py`), each command's CPU and peak memory at "
             f"{sizes[-1]:,} objects:", "", "  | command | CPU | peak memory |", "  | --- | --- | --- |"]
    for name, cells in rows:
        measured = re.findall(r"([\d.]+) s CPU\s+(\d+) MB", cells)
        if len(measured) != len(sizes):
            raise FiguresError(f"pool_scale: the row {name!r} has {len(measured)} sizes, the header {len(sizes)}")
        cpu_s, memory_mb = measured[-1]
        lines.append(f"  | `{name}` | {_number(cpu_s):.1f} s | {memory_mb} MB |")
    return "\n".join(lines)


def cli_startup(text: str) -> str:
    """`collect --help` against importing typer and bare Python."""
    bare = _find(r"^bare python\s+(\d+) ms", text, "cli_startup")
    typer_ms = _find(r"^python -c 'import typer'\s+(\d+) ms", text, "cli_startup")
    help_ms = _find(r"^collect --help\s+(\d+) ms", text, "cli_startup")
    return (f"- `collect --help` takes {help_ms.group(1)} ms, against {typer_ms.group(1)} ms for importing typer "
            f"and {bare.group(1)} ms for bare Python (`python benchmarks/cli_startup.py`).")


#: Each benchmark's figures, as README markdown from its printed output.
RENDERERS: dict[str, Callable[[str], str]] = {
    "campaign_speed": campaign_speed, "catalog_speed": catalog_speed, "pool_scale": pool_scale,
    "cli_startup": cli_startup,
}


_KEEP_TOGETHER = re.compile(r"`[^`]*`|\d (?:s|ms|us|MB)\b")
_NO_BREAK = "\x00"


def _wrapped(markdown: str) -> str:
    """Bullets wrapped at the README's width, never inside `code` or between a number and its unit (tables and
    blank lines as they are)."""
    def fill(line: str) -> str:
        joined = _KEEP_TOGETHER.sub(lambda match: match.group(0).replace(" ", _NO_BREAK), line)
        wrapped = textwrap.fill(joined, width=WIDTH, subsequent_indent="  ", break_long_words=False,
                                break_on_hyphens=False)
        return wrapped.replace(_NO_BREAK, " ")

    return "\n".join(fill(line) if line.startswith("- ") else line for line in markdown.splitlines())


def rewrite(readme_text: str, outputs: dict[str, str]) -> str:
    """The README text with the block of each benchmark in outputs rewritten from its printed output."""
    for name, output in outputs.items():
        if name not in RENDERERS:
            raise FiguresError(f"no README figures for a benchmark named {name!r}; known: {', '.join(RENDERERS)}")
        start, end = f"<!-- benchmark:{name} -->", f"<!-- /benchmark:{name} -->"
        pattern = re.compile(re.escape(start) + r"\n.*?" + re.escape(end), re.DOTALL)
        if len(pattern.findall(readme_text)) != 1:
            raise FiguresError(f"the README needs exactly one block {start} ... {end}")
        block = f"{start}\n{_wrapped(RENDERERS[name](output))}\n{end}"
        readme_text = pattern.sub(lambda _match, block=block: block, readme_text)
    return readme_text


def _run(name: str) -> str:
    """Run one benchmark with this interpreter and return what it printed."""
    script = ROOT / "benchmarks" / f"{name}.py"
    print(f"running {script.name} ...", file=sys.stderr)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FiguresError(f"{script.name} failed (exit {proc.returncode}): {proc.stderr.strip()[-500:]}")
    return proc.stdout


def main(argv: list[str] | None = None) -> int:
    """Rewrite README.md's figure blocks from the outputs given (NAME=FILE) or from benchmarks run (--run)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("outputs", nargs="*", help="NAME=FILE: the saved output of benchmarks/NAME.py")
    parser.add_argument("--run", nargs="+", default=[], metavar="NAME", help="run these benchmarks first")
    parser.add_argument("--readme", type=Path, default=README, help="the README to rewrite (default: the repo's)")
    args = parser.parse_args(argv)
    try:
        outputs: dict[str, str] = {}
        for item in args.outputs:
            name, separator, file = item.partition("=")
            if not separator:
                raise FiguresError(f"{item!r}: give NAME=FILE, e.g. pool_scale=pool_scale.txt")
            outputs[name] = Path(file).read_text(encoding="utf-8")
        outputs.update({name: _run(name) for name in args.run})
        if not outputs:
            raise FiguresError("nothing to do: give NAME=FILE outputs or --run NAME")
        text = args.readme.read_text(encoding="utf-8")
        args.readme.write_text(rewrite(text, outputs), encoding="utf-8")
    except (FiguresError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"rewrote the figures of {', '.join(outputs)} in {args.readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
