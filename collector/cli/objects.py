"""``collect objects``: the object catalog."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from forcepool.collector.cli.exit_codes import EXIT_OK
from forcepool.collector.cli.options import CatalogOption, JsonOption, print_json
from forcepool.collector.cli.support import exits_cleanly, print_table
from forcepool.datasets.catalog import load_catalog

objects_app = typer.Typer(help="The object catalog.", no_args_is_help=True)


@objects_app.command("list")
@exits_cleanly
def objects_list(catalog: Optional[list[Path]] = CatalogOption, json_output: bool = JsonOption) -> int:
    """List the objects in the catalog (built-in plus --catalog files)."""
    objects = list(load_catalog(list(catalog or [])))
    if json_output:
        print_json([obj.to_dict() for obj in objects])
        return EXIT_OK
    cells: dict[str, list[str]] = {
        "id": [obj.id for obj in objects], "name": [obj.name for obj in objects],
        "category": [obj.category for obj in objects], "mass (g)": [f"{obj.mass_g:g}" for obj in objects],
        "shape": [obj.shape for obj in objects],
        "size (mm)": [" x ".join(f"{v:g}" for v in obj.size_mm) for obj in objects],
        "friction": [f"{obj.friction:g}" for obj in objects],
    }
    print_table(f"{len(objects)} objects", cells, numeric=("mass (g)", "friction"), never_cut=("id", "category"))
    return EXIT_OK
