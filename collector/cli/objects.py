"""``collect objects``: the object catalog."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from forcepool.collector.cli.exit_codes import EXIT_OK
from forcepool.collector.cli.options import CatalogOption, JsonOption, print_json
from forcepool.collector.cli.support import exits_cleanly, out_console
from forcepool.datasets.catalog import load_catalog

objects_app = typer.Typer(help="The object catalog.", no_args_is_help=True)
_out = out_console


@objects_app.command("list")
@exits_cleanly
def objects_list(catalog: Optional[list[Path]] = CatalogOption, json_output: bool = JsonOption) -> int:
    """List the objects in the catalog (built-in plus --catalog files)."""
    objects = list(load_catalog(list(catalog or [])))
    if json_output:
        print_json([obj.to_dict() for obj in objects])
        return EXIT_OK
    table = Table(title=f"{len(objects)} objects")
    for column in ("id", "name", "category", "mass (g)", "shape", "size (mm)", "friction"):
        table.add_column(column)
    for obj in objects:
        size = " x ".join(f"{v:g}" for v in obj.size_mm)
        table.add_row(obj.id, obj.name, obj.category, f"{obj.mass_g:g}", obj.shape, size, f"{obj.friction:g}")
    _out.print(table)
    return EXIT_OK
