"""Import of a pool published in the Exp-Force CSV layout: bad rows by line, all-or-nothing, --skip-bad, categories
from the catalog or "unknown", images copied, no double import, and a round trip through the export."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from forcepool.datasets.catalog import load_catalog
from forcepool.datasets.export import export_pool
from forcepool.datasets.import_pool import UNKNOWN_CATEGORY, import_expforce_csv, parse_expforce_csv
from forcepool.datasets.pool import IMPORTED_SOURCE, Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.protocols.errors import ConfigurationError, PoolError

HEADER = "Object,Image,Mass,Gripping Force\n"


@pytest.fixture
def published(tmp_path: Path, helpers: SimpleNamespace) -> Path:
    """A published pool: a CSV and its images in one folder."""
    import cv2

    folder = tmp_path / "published"
    folder.mkdir()
    for index, name in enumerate(("mustard.jpg", "straw.png", "ceramic-owl.png")):
        assert cv2.imwrite(str(folder / name), helpers.random_image(index))
    (folder / "pool.csv").write_text(
        HEADER + "Mustard Bottle,mustard.jpg,603,2.75\nplastic_straw,straw.png,1.0,0.25\n"
        "Ceramic Owl,ceramic-owl.png,212.5,3.5\nSpoon,,35,1.0\n", encoding="utf-8")
    return folder


def _table(root: Path) -> dict[str, dict[str, object]]:
    return {row["id"]: row for row in load_pool_table(root).to_dict(orient="records")}


def test_rows_become_imported_sessions(published: Path, tmp_path: Path) -> None:
    root = tmp_path / "pool"
    summary = import_expforce_csv(root, published / "pool.csv")
    assert [oid for oid, _ in summary.imported] == ["mustard", "plastic_straw", "ceramic_owl", "spoon"]
    assert summary.unknown_category == ["ceramic_owl", "spoon"] and summary.without_image == ["spoon"]
    table = _table(root)
    catalog = load_catalog()
    assert table["mustard"]["category"] == catalog["mustard"].category  # by its name, less the "(YCB 006)"
    assert table["plastic_straw"]["category"] == catalog["plastic_straw"].category  # matched by id
    assert table["ceramic_owl"]["category"] == UNKNOWN_CATEGORY and table["ceramic_owl"]["name"] == "Ceramic Owl"
    assert table["mustard"]["mass_g"] == 603.0 and table["mustard"]["f_star_n"] == 2.75
    assert table["ceramic_owl"]["mass_g"] == 212.5 and table["ceramic_owl"]["f_star_n"] == 3.5
    assert all(row["source"] == IMPORTED_SOURCE and list(row["trial_forces_n"]) == [] for row in table.values())
    image = Path(str(table["mustard"]["image_path"]))
    assert image.is_file() and image.suffix == ".jpg" and not image.is_symlink()
    assert image.read_bytes() == (published / "mustard.jpg").read_bytes()
    assert Pool(root).root in image.parents  # copied into the session
    assert not isinstance(table["spoon"]["image_path"], str)  # None (NaN once pandas has typed the column)
    session = Pool(root).sessions("mustard")[0]
    assert session.trials == [] and session.record["imported_from"]["line"] == 2
    assert not (session.dir / "logs").exists()


@pytest.mark.parametrize(("text", "line", "reason"), [
    ("Object,Image,Mass\nstraw,straw.png,1\n", 1, r"header lacks the column\(s\) Gripping Force"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,35\n", 3, r"missing column\(s\) Gripping Force"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,heavy,1.0\n", 3, r"Mass must be a number \(g\), got 'heavy'"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,35,-1.0\n", 3, "Gripping Force is negative"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,35,1e300\n", 3, "Gripping Force must be at most 200 N"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,1e300,0.5\n", 3, "Mass must be > 0 g and at most 100000 g"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,35,1.1\n", 3, r"Gripping Force 1\.1 N is not a multiple of 0\.25 N"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,spoon.txt,35,1.0\n", 3, r"image .*spoon\.txt is not an image file"),
    (HEADER + "straw,straw.png,1,0.25\n\nStraw,,1,0.5\n", 4, "object 'straw' is already on line 2"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,0,1.0\n", 3, "Mass must be > 0 g"),
    (HEADER + "straw,straw.png,1,0.25\nspoon,,35,nan\n", 3, "Gripping Force must be finite"),
])
def test_every_bad_row_names_its_line_and_nothing_is_imported(published: Path, tmp_path: Path, text: str,
                                                             line: int, reason: str) -> None:
    path = published / "bad.csv"
    path.write_text(text, encoding="utf-8")
    root = tmp_path / "pool"
    pattern = rf"bad\.csv: 1 bad row\(s\), nothing imported: line {line}: {reason}"
    if line == 1:
        pattern = rf"bad\.csv:1: .*{reason}"
    with pytest.raises(ConfigurationError, match=pattern):
        import_expforce_csv(root, path)
    assert Pool(root).object_ids() == [] and not (root / ".staging").exists()


def test_all_bad_rows_are_named_and_skip_bad_imports_the_good_ones(published: Path, tmp_path: Path) -> None:
    path = published / "mixed.csv"
    path.write_text(HEADER + "straw,straw.png,1,0.25\nspoon,,35,-2\nmustard,mustard.jpg,603,2.75\nfork,,x,1\n",
                    encoding="utf-8")
    root = tmp_path / "pool"
    with pytest.raises(ConfigurationError, match=r"2 bad row\(s\), nothing imported: line 3: .*; line 5: ") as caught:
        import_expforce_csv(root, path)
    assert "--skip-bad" in (caught.value.hint or "") and Pool(root).object_ids() == []
    summary = import_expforce_csv(root, path, skip_bad=True)
    assert [oid for oid, _ in summary.imported] == ["straw", "mustard"]
    assert [(b.line, b.reason.split()[0]) for b in summary.skipped] == [(3, "Gripping"), (5, "Mass")]
    assert Pool(root).object_ids() == ["mustard", "straw"]


def test_the_same_file_is_not_imported_twice(published: Path, tmp_path: Path) -> None:
    root = tmp_path / "pool"
    import_expforce_csv(root, published / "pool.csv")
    again = import_expforce_csv(root, published / "pool.csv")
    assert again.imported == [] and [line for line, _ in again.already_imported] == [2, 3, 4, 5]
    assert len(Pool(root).sessions()) == 4


def test_images_can_live_elsewhere(published: Path, tmp_path: Path) -> None:
    elsewhere = tmp_path / "csv"
    elsewhere.mkdir()
    (elsewhere / "pool.csv").write_text(HEADER + "straw,straw.png,1,0.25\n", encoding="utf-8")
    summary = import_expforce_csv(tmp_path / "pool", elsewhere / "pool.csv", images_dir=published)
    assert [oid for oid, _ in summary.imported] == ["straw"] and summary.missing_image == []
    assert _table(tmp_path / "pool")["straw"]["image_path"].endswith(".png")
    with pytest.raises(ConfigurationError, match="not a directory"):
        parse_expforce_csv(elsewhere / "pool.csv", images_dir=tmp_path / "none")


def test_a_table_without_its_image_files_imports_and_the_imagefolder_leaves_those_out(
        published: Path, tmp_path: Path) -> None:
    """A published table is often shared without its images: every row imports, those without a file have no image,
    and the image-based export lists them as not exported while the jsonl keeps them."""
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "pool.csv").write_text(HEADER + "straw,straw.png,1,0.25\nmustard,mustard.jpg,603,2.75\n",
                                    encoding="utf-8")
    (alone / "straw.png").write_bytes((published / "straw.png").read_bytes())  # one of the two images came along
    root = tmp_path / "pool"
    summary = import_expforce_csv(root, alone / "pool.csv")
    assert [oid for oid, _ in summary.imported] == ["straw", "mustard"]
    assert summary.without_image == ["mustard"] and summary.missing_image == [("mustard", alone / "mustard.jpg")]
    assert summary.as_dict()["missing_image"] == [{"id": "mustard", "image": str(alone / "mustard.jpg")}]
    table = _table(root)
    assert not isinstance(table["mustard"]["image_path"], str) and table["mustard"]["f_star_n"] == 2.75
    assert Pool(root).sessions("mustard")[0].record["imported_from"]["image"] == str(alone / "mustard.jpg")
    images = export_pool(root, tmp_path / "imagefolder", "imagefolder")
    assert images.left_out_no_image == ["mustard"]
    assert export_pool(root, tmp_path / "jsonl", "jsonl").without_image == ["mustard"]


def test_round_trip_export_then_import_keeps_f_star_and_mass(tmp_path: Path, helpers: SimpleNamespace) -> None:
    source = Pool(tmp_path / "measured")
    for position, object_id in enumerate(("egg", "mustard", "foam_brick", "tennis_ball")):
        helpers.measure(source, object_id, n_trials=1, f_star_n=0.25 * (3 * position + 1))
    export_pool(source.root, tmp_path / "export", "expforce-csv")
    summary = import_expforce_csv(tmp_path / "imported", tmp_path / "export" / "pool.csv")
    assert summary.unknown_category == [] and summary.without_image == []
    before, after = _table(source.root), _table(tmp_path / "imported")
    assert sorted(before) == sorted(after)
    for object_id in before:
        assert after[object_id]["f_star_n"] == before[object_id]["f_star_n"]
        assert after[object_id]["mass_g"] == before[object_id]["mass_g"]
        assert after[object_id]["category"] == before[object_id]["category"]
        assert after[object_id]["source"] == IMPORTED_SOURCE
        assert Path(str(after[object_id]["image_path"])).read_bytes() == Path(
            str(before[object_id]["image_path"])).read_bytes()


def test_the_pool_stays_strict_for_other_sources(tmp_path: Path, helpers: SimpleNamespace) -> None:
    pool = Pool(tmp_path / "pool")
    with pool.begin_session("egg") as builder:
        record = helpers.make_record("egg", [helpers.write_trial_files(builder, 0, n_tactile=2)])
        with pytest.raises(PoolError, match="only 'imported' sessions have a session-level 'image'"):
            builder.commit({**record, "image": None})
        with pytest.raises(PoolError, match=r"trials\[0\]\.log = None"):
            builder.commit({**record, "trials": [{**record["trials"][0], "log": None}]})
        with pytest.raises(PoolError, match="an 'imported' session has no trials"):
            builder.commit({**record, "source": IMPORTED_SOURCE})
        with pytest.raises(PoolError, match="does not exist"):
            builder.commit({**record, "source": IMPORTED_SOURCE, "trials": [], "image": "images/none.png"})


def test_two_imports_of_one_file_at_once_import_each_row_once(tmp_path: Path) -> None:
    """Both processes race for the pool; its writer lock makes one of them find the rows already imported."""
    import subprocess
    import sys

    csv_path = tmp_path / "big.csv"
    csv_path.write_text(HEADER + "".join(f"object {i},,{10 + i},{0.25 * (1 + i % 20)}\n" for i in range(300)),
                        encoding="utf-8")
    collect = str(Path(sys.executable).with_name("collect"))
    root = tmp_path / "pool"
    command = [collect, "pool", "import", str(csv_path), "--format", "expforce-csv", "--pool", str(root)]
    first, second = (subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                     for _ in range(2))
    for process in (first, second):
        _, stderr = process.communicate(timeout=300)
        assert process.returncode == 0, stderr
    sessions = Pool(root).sessions()
    assert len(sessions) == 300 and len({s.object_id for s in sessions}) == 300


class _Killed(BaseException):
    """Stands for the process dying at that instant: nothing after it runs, no cleanup code catches it."""


def _kill_at_call(monkeypatch: pytest.MonkeyPatch, module: object, name: str, call: int) -> None:
    real = getattr(module, name)
    calls = [0]

    def dying(*args: object, **kwargs: object) -> object:
        calls[0] += 1
        if calls[0] == call:
            raise _Killed
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, dying)


@pytest.mark.parametrize(("module_name", "function", "call"), [
    ("shutil", "copyfile", 2),  # while staging the rows (copying the second image)
    ("forcepool.datasets.pool_batch", "commit_directory", 3),  # after the commit point, moving the third session
])
def test_a_killed_import_shows_all_rows_or_none_and_the_next_writer_finishes_it(
        published: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, module_name: str, function: str,
        call: int) -> None:
    import importlib

    from forcepool.datasets.pool_check import check_pool

    root = tmp_path / "pool"
    with monkeypatch.context() as patch:
        _kill_at_call(patch, importlib.import_module(module_name), function, call)
        with pytest.raises(_Killed):
            import_expforce_csv(root, published / "pool.csv")
    assert Pool(root).sessions() == [] and load_pool_table(root).empty
    committed = function == "commit_directory"
    assert [p.kind for p in check_pool(root)] == ["unfinished_batch" if committed else "staged_dead"]
    summary = import_expforce_csv(root, published / "pool.csv")  # its lock finishes or removes the batch first
    assert len(summary.already_imported if committed else summary.imported) == 4
    assert len(Pool(root).sessions()) == 4 and check_pool(root) == []


def test_an_import_killed_at_any_instant_leaves_all_or_nothing(tmp_path: Path) -> None:
    """A real SIGKILL at several instants of a 300-row import: the pool lists 0 or 300 rows, and `pool check
    --repair` (or the next import) leaves all 300 and a healthy pool."""
    import signal
    import subprocess
    import sys
    import time

    from forcepool.datasets.pool_check import check_pool, repair_pool

    csv_path = tmp_path / "big.csv"
    csv_path.write_text(HEADER + "".join(f"object {i},,{10 + i},0.5\n" for i in range(300)), encoding="utf-8")
    collect = str(Path(sys.executable).with_name("collect"))
    for attempt, delay_s in enumerate((0.5, 1.0, 1.5, 2.5)):
        root = tmp_path / f"pool-{attempt}"
        process = subprocess.Popen([collect, "pool", "import", str(csv_path), "--format", "expforce-csv",
                                    "--pool", str(root)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay_s)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=60)
        assert len(Pool(root).sessions()) in (0, 300) if root.exists() else True
        if root.exists():
            repair_pool(root)
            assert check_pool(root) == []
        import_expforce_csv(root, csv_path)
        assert len(Pool(root).sessions()) == 300 and check_pool(root) == []
