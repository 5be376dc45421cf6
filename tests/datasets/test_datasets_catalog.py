"""Tests of the object catalog: the built-in objects and the validation of user files."""

from __future__ import annotations

from pathlib import Path

import pytest

from forcepool.datasets.catalog import CATEGORIES, CatalogObject, load_catalog
from forcepool.protocols.errors import ConfigurationError

GOOD = """
[[object]]
id = "my_box"
name = "my box"
category = "cuboid"
mass_g = 100
shape = "box"
size_mm = [40, 50, 60]
friction = 0.8
"""

#: Built-in objects meant to show a failure of the automatic protocol (force limit).
FAILURE_DEMOS = {"bleach_cleanser"}


def write(tmp_path: Path, text: str, name: str = "extra.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_builtin_catalog_covers_categories_and_rules() -> None:
    catalog = load_catalog()
    assert len(catalog) >= 24
    assert {o.category for o in catalog} == set(CATEGORIES)
    mustard = catalog["mustard"]
    assert mustard.mass_g == 603.0 and mustard.category == "bottle"
    assert catalog["sugar_box"].mass_g == 514.0
    assert catalog["tennis_ball"].shape == "sphere"
    colours = [o.rgba for o in catalog]
    assert len(set(colours)) == len(colours), "each built-in object has a distinct colour"
    for obj in catalog:
        assert obj.grasp_width_mm < 95.0, obj.id
        assert 0.4 <= obj.friction <= 1.2, obj.id
        assert obj.description and len(obj.description) < 120, obj.id
        if obj.fragile:
            assert obj.crush_force_n is not None, obj.id
        if obj.id not in FAILURE_DEMOS:
            assert obj.hold_force_n < 9.5, obj.id
    for demo in FAILURE_DEMOS:
        assert catalog[demo].hold_force_n > 10.0


def test_lookup_iteration_and_did_you_mean() -> None:
    catalog = load_catalog()
    assert "mustard" in catalog and "nope" not in catalog
    assert [o.id for o in catalog] == catalog.ids()
    assert catalog.closest_ids("mustad")[0] == "mustard"
    with pytest.raises(ConfigurationError, match="did you mean 'mustard'"):
        catalog.get("mustrd")


def test_user_file_adds_and_overrides(tmp_path: Path) -> None:
    override = GOOD + """
[[object]]
id = "mustard"
name = "my mustard"
category = "bottle"
mass_g = 400.0
shape = "cylinder"
size_mm = [55.0, 180.0]
friction = 0.9
rgba = [0.1, 0.2, 0.3, 1.0]
crush_force_n = 50
"""
    builtin_count = len(load_catalog())
    catalog = load_catalog([write(tmp_path, override)])
    assert len(catalog) == builtin_count + 1
    assert catalog["my_box"] == CatalogObject(id="my_box", name="my box", category="cuboid", mass_g=100.0,
                                              shape="box", size_mm=(40.0, 50.0, 60.0), friction=0.8)
    assert catalog["mustard"].mass_g == 400.0 and catalog["mustard"].rgba == (0.1, 0.2, 0.3, 1.0)
    snapshot = catalog["mustard"].to_dict()
    assert snapshot["size_mm"] == [55.0, 180.0] and snapshot["crush_force_n"] == 50.0


@pytest.mark.parametrize(
    ("replace", "by", "expected"),
    [
        ('mass_g = 100', 'mass_g = -5', r"'my_box'.*mass_g = -5: must be greater than 0"),
        ('mass_g = 100', 'mass_g = "heavy"', r"'my_box'.*mass_g = 'heavy': must be a valid number"),
        ('mass_g = 100', 'mass_g = true', r"mass_g = True: must be a valid number"),
        ('mass_g = 100\n', '', r"'my_box'.*the field 'mass_g' is required"),
        ('category = "cuboid"', 'category = "blob"', r"category = 'blob': must be 'fragile-light', .* or 'odd'"),
        ('shape = "box"', 'shape = "torus"', r"shape = 'torus': must be 'box', 'cylinder' or 'sphere'"),
        ('size_mm = [40, 50, 60]', 'size_mm = [40, 50]', r"size_mm of a box must be \[x, y, z\]"),
        ('size_mm = [40, 50, 60]', 'size_mm = [40, 0, 60]', r"size_mm\[1\] = 0: must be greater than 0"),
        ('friction = 0.8', 'friction = 0', r"friction = 0: must be greater than 0"),
        ('friction = 0.8', 'friction = 0.8\ncolour = "red"', r"unknown field 'colour'"),
        ('friction = 0.8', 'friction = 0.8\nrgba = [1, 2, 3, 4]', r"rgba = \[1, 2, 3, 4\]: must be 4 numbers in 0..1"),
        ('friction = 0.8', 'friction = 0.8\nrgba = [1, 1]', r"rgba = \[1, 1\]: must be 4 numbers in 0..1"),
        ('id = "my_box"', 'id = "My Box"', r"\[\[object\]\] 1 \('My Box'\).*id = 'My Box': must be a slug"),
        ('id = "my_box"\n', '', r"\[\[object\]\] 1: the field 'id' is required"),
    ],
)
def test_bad_values_are_one_clear_error(tmp_path: Path, replace: str, by: str, expected: str) -> None:
    assert replace in GOOD
    path = write(tmp_path, GOOD.replace(replace, by, 1))
    with pytest.raises(ConfigurationError, match=expected) as info:
        load_catalog([path])
    assert str(path) in str(info.value)


def test_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="not valid TOML"):
        load_catalog([write(tmp_path, "[[object]\nid = 1")])
    with pytest.raises(ConfigurationError, match="unknown top-level key"):
        load_catalog([write(tmp_path, 'objects = 3')])
    with pytest.raises(ConfigurationError, match="array of tables"):
        load_catalog([write(tmp_path, '[object]\nid = "x"')])
    with pytest.raises(ConfigurationError, match="duplicate id"):
        load_catalog([write(tmp_path, GOOD + GOOD)])
    with pytest.raises(ConfigurationError, match="cannot read catalog file"):
        load_catalog([tmp_path / "missing.toml"])
    # The second object is the bad one: the error names it as the file's author counts (from 1) and its id.
    with pytest.raises(ConfigurationError, match=r"\[\[object\]\] 2 \('other'\).*friction"):
        load_catalog([write(tmp_path, GOOD + GOOD.replace("my_box", "other").replace("0.8", "-1"))])
