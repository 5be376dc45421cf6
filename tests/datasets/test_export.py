"""Export: jsonl with its manifest, a Hugging Face imagefolder that `datasets` loads, the Exp-Force CSV, folds,
protocols never mixed unless asked, and atomic writes that replace only a previous export."""

from __future__ import annotations

import csv
import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.descriptions import describe
from forcepool.datasets.evaluation import cross_validate
from forcepool.datasets.export import MANIFEST_NAME, export_pool, kfold_splits
from forcepool.datasets.pool import IMPORTED_SOURCE, Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.protocols.errors import ConfigurationError, PoolError

MEASURED = ("egg", "foam_brick", "mustard", "paper_cup", "tennis_ball")


def _commit(pool: Pool, helpers: SimpleNamespace, object_id: str, protocol: dict[str, Any] | None = None,
            **kwargs: Any) -> Path:
    with pool.begin_session(object_id) as builder:
        paths = [helpers.write_trial_files(builder, i, n_tactile=5) for i in range(2)]
        record = helpers.make_record(object_id, paths, **kwargs)
        if protocol is not None:
            record["protocol"] = protocol
        return builder.commit(record)


def _imported(pool: Pool, object_id: str, f_star_n: float) -> Path:
    """An imported session without an image, as the importer writes it."""
    with pool.begin_session(object_id) as builder:
        return builder.commit({
            "object": {"id": object_id, "name": object_id.replace("_", " "), "category": "unknown", "mass_g": 12.0,
                       "description": ""},
            "protocol": {"version": "1", "start_force_n": 0.25}, "rig": {"name": "unknown"}, "seed": 0,
            "started_at": "2026-01-01T00:00:00Z", "ended_at": "2026-01-01T00:00:00Z", "source": IMPORTED_SOURCE,
            "status": "measured", "f_star_n": f_star_n, "failure_reason": None, "trials": [], "image": None,
        })


@pytest.fixture
def pool_root(tmp_path: Path, helpers: SimpleNamespace) -> Path:
    pool = Pool(tmp_path / "pool")
    for position, object_id in enumerate(MEASURED):
        _commit(pool, helpers, object_id, f_star_n=0.25 * (position + 1))
    _commit(pool, helpers, "drill", status="needs_teleop", f_star_n=None, forces_n=[None])
    _commit(pool, helpers, "banana", status="aborted", f_star_n=None, forces_n=[None])
    describe(pool.root, "egg", "A brown egg.")
    return pool.root


def _manifest(out: Path) -> dict[str, Any]:
    return json.loads((out / MANIFEST_NAME).read_text(encoding="utf-8"))


def test_jsonl_has_one_record_per_object_with_images_and_a_manifest(pool_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    summary = export_pool(pool_root, out, "jsonl")
    assert summary.exported == sorted(MEASURED) and summary.needs_teleop == ["drill"] and summary.aborted == ["banana"]
    records = [json.loads(line) for line in (out / "pool.jsonl").read_text(encoding="utf-8").splitlines()]
    assert [r["id"] for r in records] == sorted(MEASURED)
    assert all(list(r) == ["id", "name", "category", "mass_g", "description", "image", "f_star_n",
                           "f_star_verified", "trial_forces_n", "source"] for r in records)
    egg = records[0]
    catalog = load_catalog()
    assert egg["name"] == catalog["egg"].name and egg["category"] == "fragile-light"
    assert egg["mass_g"] == catalog["egg"].mass_g and egg["description"] == "A brown egg."
    assert egg["f_star_n"] == 0.25 and egg["trial_forces_n"] == [1.0, 1.1] and egg["source"] == "auto"
    assert egg["image"] == "images/egg.png" and not Path(egg["image"]).is_absolute()
    source_image = next((pool_root / "objects" / "egg" / "sessions").iterdir()) / "images" / "trial-0.png"
    assert (out / egg["image"]).read_bytes() == source_image.read_bytes()

    manifest = _manifest(out)
    assert manifest["format"] == "jsonl" and manifest["forcepool_version"] == importlib.metadata.version("forcepool")
    assert manifest["units"]["mass_g"] == "g" and manifest["units"]["f_star_n"] == "N"
    assert manifest["units"]["trial_forces_n"] == "N"
    assert manifest["protocol"] == {"version": "1", "start_force_n": 0.25}
    assert manifest["left_out"]["needs_teleop"] == ["drill"] and manifest["count"] == len(MEASURED)
    assert manifest["folds"] is None and not (out / "folds").exists()


def _load_with_hugging_face(out: Path, tmp_path: Path) -> dict[str, Any]:
    """The export loaded by Hugging Face datasets as a user does (by its folder, which reads the dataset card):
    its column names, its features and its rows (images as their sizes)."""
    code = (
        "import json, sys, datasets\n"
        "ds = datasets.load_dataset(sys.argv[1], cache_dir=sys.argv[2], split='train')\n"
        "rows = [{k: v for k, v in r.items() if k != 'image'} | {'size': list(r['image'].size)} for r in ds]\n"
        "print(json.dumps({'columns': ds.column_names, 'features': str(ds.features), 'rows': rows}))\n"
    )
    env = {**os.environ, "HF_DATASETS_OFFLINE": "1", "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf-home")}
    # Run from tmp_path: the repository root holds a folder named datasets that would shadow Hugging Face's.
    proc = subprocess.run([sys.executable, "-c", code, str(out), str(tmp_path / f"hf-cache-{out.name}")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    loaded: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return loaded


def test_the_imagefolder_export_loads_with_hugging_face_datasets(pool_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "hf"
    export_pool(pool_root, out, "imagefolder", folds=2, seed=3)
    loaded = _load_with_hugging_face(out, tmp_path)
    assert loaded["columns"] == ["image", "id", "name", "category", "mass_g", "description", "f_star_n",
                                 "f_star_verified", "trial_forces_n", "source"]
    rows = sorted(loaded["rows"], key=lambda r: r["id"])
    assert [r["id"] for r in rows] == sorted(MEASURED)
    assert rows[0]["description"] == "A brown egg." and rows[0]["f_star_n"] == 0.25
    assert rows[-1]["f_star_n"] == 1.25 and rows[-1]["category"] == load_catalog()["tennis_ball"].category
    assert all(r["size"] == [64, 48] for r in rows) and all(r["trial_forces_n"] == [1.0, 1.1] for r in rows)


def test_the_expforce_csv_has_exactly_the_published_columns(pool_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    export_pool(pool_root, out, "expforce-csv")
    with open(out / "pool.csv", encoding="utf-8", newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader)
        rows = list(reader)
    assert header == ["Object", "Image", "Mass", "Gripping Force"]
    catalog = load_catalog()
    assert [r[0] for r in rows] == [catalog[i].name for i in sorted(MEASURED)]
    egg = rows[0]
    assert float(egg[2]) == catalog["egg"].mass_g and float(egg[3]) == 0.25
    assert all((out / r[1]).is_file() and (out / r[1]).parent == out for r in rows)


def test_every_imagefolder_export_loads_with_the_same_declared_schema(pool_root: Path, tmp_path: Path,
                                                                      helpers: SimpleNamespace) -> None:
    """An imported pool has no trials: inferred from its rows, trial_forces_n would load as a list of nulls. The
    dataset card declares the features, so it loads exactly as a measured pool does."""
    import cv2

    from forcepool.datasets.import_pool import import_expforce_csv

    published = tmp_path / "published"
    published.mkdir()
    for index, name in enumerate(("blue_mug", "red_cup")):
        assert cv2.imwrite(str(published / f"{name}.png"), helpers.random_image(index))
    (published / "pool.csv").write_text("Object,Image,Mass,Gripping Force\nblue mug,blue_mug.png,120,1.5\n"
                                        "red cup,red_cup.png,30,1.0\n", encoding="utf-8")
    import_expforce_csv(tmp_path / "imported", published / "pool.csv")
    export_pool(tmp_path / "imported", tmp_path / "from-import", "imagefolder")
    export_pool(pool_root, tmp_path / "from-measured", "imagefolder")
    from_import = _load_with_hugging_face(tmp_path / "from-import", tmp_path)
    from_measured = _load_with_hugging_face(tmp_path / "from-measured", tmp_path)
    assert "'trial_forces_n': List(Value('float64'))" in from_import["features"]
    assert from_import["features"] == from_measured["features"]
    assert [r["trial_forces_n"] for r in from_import["rows"]] == [[], []]
    card = (tmp_path / "from-import" / "README.md").read_text(encoding="utf-8")
    assert card.startswith("---\nconfigs:\n") and "f_star_n" in card
    assert "README.md" in _manifest(tmp_path / "from-import")["files"]


def test_objects_without_an_image_are_exported_without_one_or_reported(pool_root: Path, tmp_path: Path) -> None:
    _imported(Pool(pool_root), "blue_mug", 2.5)
    jsonl = export_pool(pool_root, tmp_path / "j", "jsonl")
    record = [json.loads(x) for x in (tmp_path / "j" / "pool.jsonl").read_text().splitlines()][0]
    assert record["id"] == "blue_mug" and record["image"] is None and record["source"] == "imported"
    assert record["trial_forces_n"] == [] and record["category"] == "unknown" and jsonl.without_image == ["blue_mug"]
    folder = export_pool(pool_root, tmp_path / "f", "imagefolder")
    assert folder.left_out_no_image == ["blue_mug"] and "blue_mug" not in folder.exported
    assert _manifest(tmp_path / "f")["left_out"]["no_image"] == ["blue_mug"]
    table = export_pool(pool_root, tmp_path / "c", "expforce-csv")
    assert table.without_image == ["blue_mug"]
    assert "blue mug,,12.0,2.5" in (tmp_path / "c" / "pool.csv").read_text(encoding="utf-8").splitlines()


@settings(max_examples=80, deadline=None)
@given(n=st.integers(2, 40), data=st.data(), seed=st.integers(0, 2**31))
def test_each_object_is_a_query_once_and_never_in_its_folds_pool(n: int, data: st.DataObject, seed: int) -> None:
    keys = [f"object-{i}" for i in range(n)]
    k = data.draw(st.integers(2, n))
    splits = kfold_splits(keys, k, seed)
    assert len(splits) == k
    queries = [key for split in splits for key in split["query"]]
    assert sorted(queries) == sorted(keys)  # every key exactly once
    for split in splits:
        assert split["query"] and not set(split["query"]) & set(split["pool"])
        assert set(split["query"]) | set(split["pool"]) == set(keys)
    sizes = [len(s["query"]) for s in splits]
    assert max(sizes) - min(sizes) <= 1
    assert kfold_splits(list(reversed(keys)), k, seed) == splits  # deterministic for a seed and set of ids


def test_folds_are_written_deterministically_and_checked(pool_root: Path, tmp_path: Path) -> None:
    first = export_pool(pool_root, tmp_path / "a", "jsonl", folds=3, seed=7)
    export_pool(pool_root, tmp_path / "b", "jsonl", folds=3, seed=7)
    assert first.folds == ["folds/fold-0.json", "folds/fold-1.json", "folds/fold-2.json"]
    folds = [json.loads((tmp_path / "a" / f).read_text()) for f in first.folds]
    assert [json.loads((tmp_path / "b" / f).read_text()) for f in first.folds] == folds
    assert sorted(q for f in folds for q in f["query"]) == sorted(MEASURED)
    assert all(not set(f["query"]) & set(f["pool"]) for f in folds)
    assert _manifest(tmp_path / "a")["folds"] == {"k": 3, "seed": 7, "files": first.folds, "not_exported": []}
    assert all(f["not_exported"] == [] for f in folds)
    csv_folds = export_pool(pool_root, tmp_path / "c", "expforce-csv", folds=3, seed=7)
    names = {object_id: load_catalog()[object_id].name for object_id in MEASURED}
    for fold, path in zip(folds, csv_folds.folds, strict=True):  # the same split, keyed by the CSV's Object
        in_csv = json.loads((tmp_path / "c" / path).read_text())
        assert in_csv["key"] == "Object" and in_csv["query"] == [names[i] for i in fold["query"]]
        assert in_csv["pool"] == [names[i] for i in fold["pool"]]
    assert [{"query": f["query"], "pool": f["pool"]} for f in folds] == kfold_splits(list(MEASURED), 3, 7)
    with pytest.raises(ConfigurationError, match="at least 6 objects"):
        export_pool(pool_root, tmp_path / "d", "jsonl", folds=6)
    assert not (tmp_path / "d").exists()


def test_folds_are_evaluations_even_for_an_object_the_format_leaves_out(pool_root: Path, tmp_path: Path) -> None:
    _imported(Pool(pool_root), "blue_mug", 2.5)  # an F* but no image: imagefolder cannot write it
    predicted = cross_validate(load_pool_table(pool_root), "median", folds=3, seed=11)
    evaluated = [sorted(predicted.loc[predicted["fold"] == k, "id"]) for k in range(3)]
    assert "blue_mug" in predicted["id"].tolist()
    for fmt in ("imagefolder", "jsonl"):
        summary = export_pool(pool_root, tmp_path / fmt, fmt, folds=3, seed=11)
        folds = [json.loads((tmp_path / fmt / f).read_text()) for f in summary.folds]
        assert [f["query"] for f in folds] == evaluated, fmt
        for fold in folds:
            everyone = set(fold["query"]) | set(fold["pool"])
            assert everyone == set(MEASURED) | {"blue_mug"}
            assert fold["not_exported"] == (["blue_mug"] if fmt == "imagefolder" else [])
    assert _manifest(tmp_path / "imagefolder")["folds"]["not_exported"] == ["blue_mug"]
    assert _manifest(tmp_path / "imagefolder")["left_out"]["no_image"] == ["blue_mug"]
    assert _manifest(tmp_path / "jsonl")["folds"]["not_exported"] == []


def test_an_out_that_cannot_be_made_is_a_pool_error_not_a_traceback(pool_root: Path, tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    afile = tmp_path / "x" / "afile"
    afile.parent.mkdir()
    afile.write_text("not a directory", encoding="utf-8")
    with pytest.raises(PoolError, match="cannot write the export to .*afile/sub"):
        export_pool(pool_root, afile / "sub", "jsonl")
    assert sorted(p.name for p in afile.parent.iterdir()) == ["afile"]  # no temporary directory left

    unlistable = tmp_path / "unlistable"
    unlistable.mkdir()
    real_iterdir = Path.iterdir

    def iterdir(self: Path):  # type: ignore[no-untyped-def]
        if self == unlistable:
            raise PermissionError(13, "Permission denied", str(self))
        return real_iterdir(self)

    monkeypatch.setattr(Path, "iterdir", iterdir)
    with pytest.raises(PoolError, match="cannot write the export to .*Permission denied"):
        export_pool(pool_root, unlistable, "jsonl")


def test_mixed_protocols_are_refused_unless_asked(pool_root: Path, tmp_path: Path, helpers: SimpleNamespace) -> None:
    _commit(Pool(pool_root), helpers, "mustard", protocol={"version": "1", "start_force_n": 0.5})
    with pytest.raises(ConfigurationError, match=r"start_force_n: 0\.25 \(egg, .*\); 0\.5 \(mustard\)") as caught:
        export_pool(pool_root, tmp_path / "out", "jsonl")
    assert "--allow-mixed-protocols" in (caught.value.hint or "")
    assert not (tmp_path / "out").exists()
    summary = export_pool(pool_root, tmp_path / "out", "jsonl", allow_mixed_protocols=True)
    manifest = _manifest(tmp_path / "out")
    assert summary.mixed_protocols and manifest["mixed_protocols"] and manifest["protocol"] is None
    assert sorted(g["parameters"]["start_force_n"] for g in manifest["protocols"]) == [0.25, 0.5]
    assert [g["objects"] for g in manifest["protocols"] if g["parameters"]["start_force_n"] == 0.5] == [["mustard"]]


def test_a_different_force_limit_is_not_a_different_protocol(pool_root: Path, tmp_path: Path,
                                                            helpers: SimpleNamespace) -> None:
    _commit(Pool(pool_root), helpers, "mustard", protocol={"version": "1", "start_force_n": 0.25,
                                                           "force_limit_n": 30.0})
    summary = export_pool(pool_root, tmp_path / "out", "jsonl")
    assert not summary.mixed_protocols and len(_manifest(tmp_path / "out")["protocols"]) == 2


def test_out_must_be_new_empty_or_a_previous_export(pool_root: Path, tmp_path: Path) -> None:
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("keep me", encoding="utf-8")
    with pytest.raises(ConfigurationError, match="not empty") as caught:
        export_pool(pool_root, busy, "jsonl")
    assert caught.value.hint and sorted(p.name for p in busy.iterdir()) == ["thesis.tex"]

    empty = tmp_path / "empty"
    empty.mkdir()
    assert not export_pool(pool_root, empty, "jsonl").replaced_previous
    again = export_pool(pool_root, empty, "imagefolder")
    assert again.replaced_previous and _manifest(empty)["format"] == "imagefolder"
    assert not (empty / "pool.jsonl").exists() and (empty / "metadata.jsonl").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy", "empty", "pool"]  # no temporary dirs left


@pytest.mark.parametrize("stray", ["my_results.txt", "my_model/", "images/my_figure.png", "folds/notes/"])
def test_replacing_an_export_refuses_files_it_did_not_write(pool_root: Path, tmp_path: Path, stray: str) -> None:
    out = tmp_path / "ex"
    export_pool(pool_root, out, "jsonl", folds=2)
    written = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert _manifest(out)["files"] == written
    path = out / stray.rstrip("/")
    if stray.endswith("/"):
        path.mkdir(parents=True)
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("mine", encoding="utf-8")
    with pytest.raises(ConfigurationError, match="did not write") as caught:
        export_pool(pool_root, out, "jsonl", folds=2)
    assert stray.rstrip("/") in str(caught.value)
    assert path.exists() and sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == sorted(
        written + ([] if stray.endswith("/") else [stray]))
    path.unlink() if path.is_file() else path.rmdir()
    assert export_pool(pool_root, out, "imagefolder").replaced_previous


def test_a_pool_with_nothing_measured_is_refused(tmp_path: Path, helpers: SimpleNamespace) -> None:
    pool = Pool(tmp_path / "pool")
    _commit(pool, helpers, "drill", status="needs_teleop", f_star_n=None, forces_n=[None])
    with pytest.raises(ConfigurationError, match=r"no object with an F\* to export \(1 need teleoperation\)"):
        export_pool(pool.root, tmp_path / "out", "jsonl")
    with pytest.raises(ConfigurationError, match="unknown export format 'parquet'"):
        export_pool(pool.root, tmp_path / "out", "parquet")


def test_datasets_modules_import_nothing_of_drivers_sim_or_collector() -> None:
    code = (
        "import sys\n"
        "import forcepool.datasets.descriptions, forcepool.datasets.export, forcepool.datasets.import_pool\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[:2] in "
        "(['forcepool', 'drivers'], ['forcepool', 'sim'], ['forcepool', 'collector']))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
