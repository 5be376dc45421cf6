"""The datasets part is data only: it imports nothing of drivers, sim or collector. And catalogs round-trip."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from forcepool.datasets.catalog import CATEGORIES, SHAPES, CatalogObject, load_catalog


def test_datasets_imports_nothing_of_drivers_sim_or_collector() -> None:
    code = (
        "import sys\n"
        "import forcepool.datasets, forcepool.datasets.catalog, forcepool.datasets.pool, "
        "forcepool.datasets.trial_log\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[:2] in "
        "(['forcepool', 'drivers'], ['forcepool', 'sim'], ['forcepool', 'collector']))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


positive = st.floats(min_value=0.001, max_value=1e4, allow_nan=False, allow_infinity=False)
unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)


@st.composite
def catalog_objects(draw: st.DrawFn) -> CatalogObject:
    shape = draw(st.sampled_from(sorted(SHAPES)))
    return CatalogObject(
        id=draw(st.from_regex(r"[a-z0-9][a-z0-9_-]{0,20}", fullmatch=True)),
        name=draw(st.text(st.characters(codec="utf-8", exclude_categories=["Cs", "Cc"]), min_size=1,
                          max_size=30).filter(lambda s: s.strip() == s and s != "")),
        category=draw(st.sampled_from(CATEGORIES)),
        mass_g=draw(positive), shape=shape,
        size_mm=tuple(draw(st.lists(positive, min_size=SHAPES[shape], max_size=SHAPES[shape]))),
        friction=draw(positive), description=draw(st.text(max_size=40)),
        crush_force_n=draw(st.none() | positive),
        rgba=tuple(draw(st.lists(unit, min_size=4, max_size=4))),  # type: ignore[arg-type]
    )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(objects=st.lists(catalog_objects(), min_size=1, max_size=4, unique_by=lambda o: o.id))
def test_catalog_files_round_trip(tmp_path: Path, objects: list[CatalogObject]) -> None:
    tables = []
    for obj in objects:
        table = obj.to_dict()
        if table["crush_force_n"] is None:
            del table["crush_force_n"]
        tables.append(table)
    path = tmp_path / "user.toml"
    path.write_text(tomli_w.dumps({"object": tables}), encoding="utf-8")
    catalog = load_catalog([path])
    for obj in objects:
        assert catalog[obj.id] == obj
