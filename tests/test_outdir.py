"""The output folder: nothing of the user's is ever deleted, stems are checked, one build
at a time, stale staging folders are cleaned, and report.json hashes the design as read."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.errors import OutputError
from linkfab.pipeline import outdir

FIX = Path(__file__).parent / "fixtures"
FOURBAR = FIX / "build-fourbar.toml"
LOCKUP = FIX / "build-lockup.toml"
OPTS = {"no_check": True, "progress": False}


def _batch(tmp_path: Path, names: dict[str, Path]) -> Path:
    d = tmp_path / "designs"
    d.mkdir(exist_ok=True)
    for stem, src in names.items():
        shutil.copy(src, d / f"{stem}.toml")
    return d


def test_a_batch_never_deletes_a_users_file_in_a_design_folder(tmp_path):
    d = _batch(tmp_path, {"a": FOURBAR, "b": FOURBAR})
    out = tmp_path / "dl"
    paths = [d / "a.toml", d / "b.toml"]
    assert all(it.ok for it in linkfab.build_many(paths, out, **OPTS))
    before = (out / "a" / "bom.csv").read_bytes()
    (out / "a" / "notes.txt").write_text("notes")
    items = linkfab.build_many(paths, out, **OPTS)
    assert [it.ok for it in items] == [False, True]
    assert "also holds 'notes.txt'" in items[0].reason and "removed" not in items[0].reason
    assert (out / "a" / "notes.txt").read_text() == "notes"
    assert (out / "a" / "bom.csv").read_bytes() == before  # the earlier build is untouched
    assert (out / "a" / "report.json").is_file()


def test_a_failing_design_removes_its_earlier_build(tmp_path):
    d = _batch(tmp_path, {"a": FOURBAR})
    out = tmp_path / "out"
    assert linkfab.build_many([d / "a.toml"], out, **OPTS)[0].ok
    shutil.copy(LOCKUP, d / "a.toml")  # now the design fails its cycle check
    it = linkfab.build_many([d / "a.toml"], out, **OPTS)[0]
    assert not it.ok and "locks up" in it.reason
    assert "its earlier build in this folder was removed" in it.reason
    assert not (out / "a").exists()


def test_removing_an_earlier_build_keeps_what_it_did_not_write_unchanged(tmp_path):
    out = tmp_path / "o"
    linkfab.build(FOURBAR, out, **OPTS)
    n = len(json.loads((out / "report.json").read_text())["files"])
    (out / "bom.csv").write_text("my edited BOM\n")  # recorded, changed since
    (out / "parts" / "notes.txt").write_text("mine")  # never recorded
    note = outdir.remove_earlier_build(out)
    assert "2 file(s) it did not write or that were changed were kept" in note and n > 10
    left = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert left == ["bom.csv", "parts/notes.txt"]
    assert (out / "bom.csv").read_text() == "my edited BOM\n"


def test_a_changed_file_of_an_earlier_build_is_never_replaced(tmp_path):
    out = tmp_path / "o"
    linkfab.build(FOURBAR, out, **OPTS)
    (out / "report.json").read_text()
    svg = out / "sheets" / "sheet-1.svg"
    svg.write_text(svg.read_text() + "<!-- my note -->")
    with pytest.raises(OutputError, match="sheets/sheet-1.svg' was changed"):
        linkfab.build(FOURBAR, out, **OPTS)
    assert svg.read_text().endswith("<!-- my note -->")


@pytest.mark.parametrize("stem", [".", ".."])
def test_a_design_whose_stem_is_no_folder_name_is_refused(tmp_path, stem):
    d = tmp_path / "designs"
    d.mkdir()
    bad = d / f"{stem}.toml"
    shutil.copy(FOURBAR, bad)
    out = tmp_path / "root"
    out.mkdir()
    (out / "mine.txt").write_text("mine")
    with pytest.raises(OutputError, match="no folder name of its own"):
        linkfab.build_many([FOURBAR, bad], out, **OPTS)
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
    assert main(["build", str(FOURBAR), str(bad), "-o", str(out)]) == 2


def test_two_designs_with_one_stem_are_refused(tmp_path):
    (tmp_path / "x").mkdir()
    shutil.copy(FOURBAR, tmp_path / "x" / "build-fourbar.toml")
    with pytest.raises(linkfab.LinkfabError, match="would both build into"):
        linkfab.build_many([FOURBAR, tmp_path / "x" / "build-fourbar.toml"], tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_a_second_build_into_a_folder_being_written_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    with outdir.locked(out):
        assert main(["build", str(FOURBAR), "-o", str(out), "--no-check"]) == 2
        err = capsys.readouterr().err
        assert "being written by another linkfab build" in err and "Traceback" not in err
        assert not out.exists()
    assert main(["build", str(FOURBAR), "-o", str(out), "--no-check"]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["o"]  # the lock file went with the lock


def test_stale_staging_folders_are_removed_by_the_next_build(tmp_path):
    out = tmp_path / "o"
    stale = [tmp_path / ".o.tmp-abc123_z", tmp_path / ".o.old-zz99aa00"]
    other = tmp_path / ".other.tmp-abc123_z"  # another output's: not ours to remove
    for p in [*stale, other]:
        p.mkdir()
        (p / "big.stl").write_bytes(b"x" * 1000)
    linkfab.build(FOURBAR, out, **OPTS)
    assert not any(p.exists() for p in stale) and other.exists()


def test_report_hashes_the_design_as_it_was_read(tmp_path):
    src = tmp_path / "d.toml"
    shutil.copy(FOURBAR, src)
    lk = linkfab.load(src)
    read = hashlib.sha256(src.read_bytes()).hexdigest()
    src.write_text(src.read_text() + "\n# changed during the build\n")
    res = linkfab.build(lk, tmp_path / "o", **OPTS)
    assert res.report["design"]["sha256"] == read == lk.source_sha256
    assert lk.replace(initial=lk.initial + 1.0).source_sha256 is None
