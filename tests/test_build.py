"""The build pipeline end to end: files re-read with independent readers, refusals that
write nothing, the CLI's exit codes, batches.

The Jansen leg is built once for the module; the other tests use small four-bars.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from test_export import bulge_area, flatten
from test_parts import concave_cylinders

import linkfab.pipeline.batch as B
import linkfab.pipeline.progress as P
from linkfab.cli.main import main
from linkfab.errors import (
    InterferenceError,
    InternalError,
    LayeringError,
    LinkfabError,
    LockupError,
)
from linkfab.kinematics.motion import simulate

pytestmark = pytest.mark.xdist_group("test_build")  # its module fixtures are built once

ROOT = Path(__file__).resolve().parents[1]
FIX = Path(__file__).parent / "fixtures"
JANSEN = ROOT / "designs" / "jansen-leg.toml"
FOURBAR = FIX / "build-fourbar.toml"
FDM = FIX / "build-fourbar-fdm.toml"
LOCKUP = FIX / "build-lockup.toml"
BAD = FIX / "build-bad.toml"


@pytest.fixture(scope="module")
def jansen(tmp_path_factory):
    out = tmp_path_factory.mktemp("jansen") / "jansen-leg"
    t0 = time.perf_counter()
    res = B.build(JANSEN, out, progress=False)
    return res, out, time.perf_counter() - t0


def leftovers(parent: Path, name: str) -> list[Path]:
    return [p for p in parent.iterdir() if p.name.startswith(f".{name}.")]


# -- the Jansen leg ------------------------------------------------------------------------


def test_jansen_writes_every_file_with_its_hash(jansen, tmp_path):
    res, out, _ = jansen  # timing: tests/bench/bench_build.py
    rep = json.loads((out / "report.json").read_text())
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert on_disk == set(rep["files"]) | {"report.json"}
    for rel, info in rep["files"].items():
        data = (out / rel).read_bytes()
        assert info["sha256"] == hashlib.sha256(data).hexdigest() == res.files[rel]
        assert info["bytes"] == len(data)
    for p in res.parts:
        sub = "parts" if p.component is not None else "pins"
        assert (out / sub / f"{p.name}.step").is_file() and (out / sub / f"{p.name}.stl").is_file()
    assert {"assembly.step", "bom.csv", "sheets/sheet-1.dxf", "sheets/sheet-1.svg"} <= on_disk
    assert not leftovers(out.parent, out.name)
    # report: design, settings, cycle, layering, interference
    assert rep["design"]["sha256"] == hashlib.sha256(JANSEN.read_bytes()).hexdigest()
    assert rep["settings"]["kerf"] == 0.15 and rep["settings"]["sheet"] == [300.0, 200.0]
    assert rep["cycle"]["complete"] is True and rep["cycle"]["samples"] == 360
    assert rep["layering"]["count"] == res.layering.count
    assert rep["layering"]["components"] == dict(res.layering.layer)
    # one Layering schema: report.json embeds what `linkfab layers --json` writes
    assert main(["layers", str(JANSEN), "--json", str(tmp_path / "layers.json")]) == 0
    assert rep["layering"] == json.loads((tmp_path / "layers.json").read_text())
    assert rep["interference"]["checked"] is True and rep["interference"]["ok"] is True
    assert set(rep["timings"]) >= {"simulate", "layering", "parts", "interference", "write"}


def test_jansen_steps_reimport_as_valid_solids_with_holes_at_the_joints(jansen):
    import build123d as bd

    res, out, _ = jansen
    lk = res.linkage
    fab = lk.fabrication
    x0 = res.motion.positions[0]  # sample 0
    for p in res.parts:
        sub = "parts" if p.component is not None else "pins"
        s = bd.import_step(out / sub / f"{p.name}.step")
        assert len(s.solids()) == 1 and s.is_valid, p.name
        assert s.volume == pytest.approx(p.volume, rel=1e-6), p.name
        if p.component is None:
            continue
        comp = lk.components[p.component]
        holes = concave_cylinders(s)
        want = [j for j in comp.joints if j in lk.pins]
        n_mount = sum(h.kind == "mount" for h in p.profile.holes)
        assert len(holes) == len(want) + n_mount, p.name
        for dia, x, y in holes:  # a pin's hole, or the crank's on the round 3 mm shaft
            shaft = p.kind == "crank" and np.hypot(x - x0[lk.joint_index("O"), 0],
                                                   y - x0[lk.joint_index("O"), 1]) < 1e-6
            want_d = 3.0 + fab.shaft_clearance if shaft else fab.pin_diameter + fab.clearance
            assert dia == pytest.approx(want_d, abs=1e-9), p.name
        centres = [np.array(h[1:]) for h in holes]
        for j in want:
            d = min(np.linalg.norm(c - x0[lk.joint_index(j)]) for c in centres)
            assert d < 1e-6, (p.name, j)


def test_jansen_stls_are_watertight(jansen):
    import trimesh

    res, out, _ = jansen
    for f in sorted(out.glob("*/*.stl")):
        m = trimesh.load(f, force="mesh")
        assert m.is_volume, f
        assert m.bounds[0][2] == pytest.approx(0.0, abs=1e-9)  # flat on the bed
    assert len(list(out.glob("*/*.stl"))) == len(res.parts)


def test_jansen_sheet_has_one_outline_per_part_and_one_circle_per_hole(jansen):
    import ezdxf

    res, out, _ = jansen
    flat = res.parts.flat
    sheets = sorted((out / "sheets").glob("*.dxf"))
    assert len(sheets) == len(res.sheets)
    n_outlines = n_circles = n_d = 0
    for f in sheets:
        msp = ezdxf.readfile(f).modelspace()
        outs = [e for e in msp.query("LWPOLYLINE") if e.dxf.layer == "OUTLINE"]
        assert all(e.closed for e in outs)
        polys = [flatten(e) for e in outs]
        boxes = [(p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()) for p in polys]
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                assert max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3]) > 0
        for x0, y0, x1, y1 in boxes:
            assert 0 <= x0 and 0 <= y0 and x1 <= 300 and y1 <= 200
        n_outlines += len(outs)
        circles = list(msp.query("CIRCLE"))
        fab = res.linkage.fabrication  # pin holes, and the crank's on the round 3 mm shaft
        radii = {round(d / 2 - fab.kerf / 2, 9) for d in (fab.hole_diameter,
                                                           3.0 + fab.shaft_clearance)}
        assert {round(c.dxf.radius, 9) for c in circles} <= radii
        n_circles += len(circles)
        n_d += sum(e.dxf.layer == "HOLES" for e in msp.query("LWPOLYLINE"))
        # outline areas: the nominal parts grown by kerf/2
        kerf = res.linkage.fabrication.kerf
        want = sorted(
            P.offset(kerf / 2).area + sum(h.area for h in P.offset(kerf / 2).holes)
            for P in (
                res.parts[n].profile
                for n in [
                    pl.name
                    for sh in res.sheets
                    for pl in sh.placements
                    if sh.index == int(f.stem.split("-")[1])
                ]
            )
        )
        assert sorted(bulge_area(e) for e in outs) == pytest.approx(want, rel=1e-9)
    assert n_outlines == len(flat)
    assert n_circles == sum(h.flat is None for p in flat for h in p.profile.holes)
    assert n_d == 0  # no motor named: the crank's shaft hole is round (see test_parts)


def test_jansen_assembly_and_bom(jansen):
    import build123d as bd

    res, out, _ = jansen
    asm = bd.import_step(out / "assembly.step")
    kids = {c.label: c for c in asm.children}
    hw = res.parts.fasteners()
    assert set(kids) == set(res.parts.names) | {p.name for p in hw}
    fab = res.linkage.fabrication
    for p in res.parts:
        bb = kids[p.name].bounding_box()
        z0 = p.layers[0] * (fab.thickness + fab.layer_gap)
        assert bb.min.Z == pytest.approx(z0, abs=1e-6)
    down = res.layering.heads_down
    assert down  # the Jansen leg saves a layer by turning a bolt over
    assert json.loads((out / "report.json").read_text())["layering"]["heads_down"] == sorted(down)
    for pin in res.parts.pins:  # the BOM tells the builder which way round
        assert pin.description.endswith("head down (nut on top)") == (pin.joint in down)
    for p in hw:  # the bolt heads on top of their pins, the nuts under them (or turned)
        pin = res.parts[f"pin-{p.joint}"]
        bb = kids[p.name].bounding_box()
        z0, z1 = pin.z
        if p.name.startswith("head-") and p.joint in down:  # head under the stack
            assert (bb.min.Z, bb.max.Z) == pytest.approx((z0 - 0.5 - 1.65, z0), abs=1e-6)
        elif p.name.startswith("head-"):
            assert (bb.min.Z, bb.max.Z) == pytest.approx((z1, z1 + 0.5 + 1.65), abs=1e-6)
        else:
            assert (bb.min.Z if p.joint in down else bb.max.Z) == pytest.approx(
                z1 if p.joint in down else z0, abs=1e-6)
            assert bb.max.X - bb.min.X == pytest.approx(7.0, abs=0.05)  # the washer
    rows = list(csv.DictReader((out / "bom.csv").open()))
    parts_rows = [r for r in rows if r["kind"] != "hardware"]
    assert sorted(r["part"] for r in parts_rows) == sorted(res.parts.names)
    files = list((out / "parts").glob("*.step")) + list((out / "pins").glob("*.step"))
    assert sum(int(r["quantity"]) for r in parts_rows) == len(files)
    kinds = {r["part"]: r["kind"] for r in parts_rows}
    assert kinds["ground"] == "frame" and kinds["crank"] == "crank" and kinds["upper"] == "plate"
    assert kinds["shaft-O"] == "shaft"


# -- process fdm ---------------------------------------------------------------------------


def _3mf_objects(path: Path) -> tuple[list[str], str]:
    """(object names, unit) of a 3MF package, read with zipfile and ElementTree."""
    import xml.etree.ElementTree as ET
    import zipfile

    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("3D/3dmodel.model"))
    ns = {"m": "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"}
    return [o.get("name") for o in root.iter(f"{{{ns['m']}}}object")], root.get("unit")


def test_fdm_build_writes_print_plates(tmp_path):
    import trimesh

    out = tmp_path / "printed"
    res = B.build(FDM, out, progress=False, bed="120x120")
    plates = sorted((out / "print").glob("plate-*.stl"))
    assert plates and not (out / "sheets").exists()
    total = 0
    for f in plates:
        m = trimesh.load(f, force="mesh")
        assert m.is_volume
        lo, hi = m.bounds
        assert lo[2] == pytest.approx(0) and hi[2] == pytest.approx(
            res.linkage.fabrication.thickness
        )
        assert lo[0] >= 0 and lo[1] >= 0 and hi[0] <= 120 and hi[1] <= 120
        total += len(m.split(only_watertight=True))
    assert total == len(res.parts.flat)
    # the same plates as 3MF (each part a named object), and every flat part in parts.3mf
    objects = {}
    for f in [*sorted((out / "print").glob("plate-*.3mf")), out / "parts.3mf"]:
        names, unit = _3mf_objects(f)
        assert unit == "millimeter"
        objects[f.name] = names
    assert sorted(n for k, v in objects.items() if k != "parts.3mf" for n in v) == sorted(
        p.name for p in res.parts.flat) == sorted(objects["parts.3mf"])
    rep = res.report
    assert rep["settings"]["process"] == "fdm" and rep["settings"]["kerf"] is None
    # the printed holes keep the design's clearance (0.4 here), no kerf
    import build123d as bd

    s = bd.import_step(out / "parts" / "rocker.step")
    assert [h[0] for h in concave_cylinders(s)] == pytest.approx([3.4, 3.4])


# -- refusals write nothing ----------------------------------------------------------------


def test_lockup_is_refused_and_nothing_is_written(tmp_path):
    out = tmp_path / "x"
    with pytest.raises(LockupError):
        B.build(LOCKUP, out, progress=False)
    assert not out.exists() and not leftovers(tmp_path, "x")


def test_infeasible_layering_is_refused(tmp_path):
    out = tmp_path / "x"
    with pytest.raises(LayeringError, match="no collision-free stack"):
        B.build(FIX / "layers-two-legs-one-crank.toml", out, progress=False)
    assert not out.exists() and not leftovers(tmp_path, "x")


def test_collision_is_refused_unless_no_check(tmp_path):
    design = FIX / "check-negative-clearance.toml"  # an interference fit at every pin
    out = tmp_path / "x"
    with pytest.raises(InterferenceError, match="parts collide: 'ground' and 'shaft-O2'"):
        B.build(design, out, progress=False)
    assert not out.exists() and not leftovers(tmp_path, "x")
    res = B.build(design, out, progress=False, no_check=True)
    assert res.interference is None
    assert json.loads((out / "report.json").read_text())["interference"] == {
        "checked": False,
        "reason": "--no-check",
    }


def test_a_failure_while_writing_leaves_no_folder(tmp_path, monkeypatch):
    import linkfab.fabrication.export as X

    def broken(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(X, "write_svg", broken)
    out = tmp_path / "deep" / "x"
    with pytest.raises(InternalError,
                       match=r"internal error in write, sheets/sheet-1.svg: RuntimeError: disk full"):
        B.build(FOURBAR, out, progress=False, no_check=True)
    assert not out.exists() and not leftovers(tmp_path, "x")


def test_output_folder_rules(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(LinkfabError, match="not a linkfab build"):
        B.build(FOURBAR, out, progress=False)
    assert (out / "notes.txt").read_text() == "keep me"
    out2 = tmp_path / "again"
    B.build(FOURBAR, out2, progress=False, no_check=True)
    B.build(FOURBAR, out2, progress=False, no_check=True)  # an earlier build is replaced
    assert (out2 / "report.json").is_file()
    (out2 / "notes.txt").write_text("mine")  # ... but never with a user's file inside it
    with pytest.raises(LinkfabError, match="also holds 'notes.txt'"):
        B.build(FOURBAR, out2, progress=False, no_check=True)
    assert (out2 / "notes.txt").read_text() == "mine"
    assert not leftovers(tmp_path, "again")
    assert oct((out2 / "bom.csv").stat().st_mode & 0o777) != oct(0o600)  # not private
    assert (out2.stat().st_mode & 0o055) == (0o777 & ~_umask() & 0o055)


def _umask() -> int:
    import os

    m = os.umask(0)
    os.umask(m)
    return m


def test_batch_removes_an_outdated_build_of_a_failing_design(tmp_path):
    import shutil

    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(FOURBAR, d / "a.toml")
    items = B.build_many([d / "a.toml"], tmp_path / "out", no_check=True, progress=False)
    assert items[0].ok and (tmp_path / "out" / "a" / "report.json").exists()
    (d / "a.toml").write_text((d / "a.toml").read_text().replace("format = 1", "format = 7"))
    items = B.build_many([d / "a.toml"], tmp_path / "out", no_check=True, progress=False)
    assert not items[0].ok and "earlier build in this folder was removed" in items[0].reason
    assert not (tmp_path / "out" / "a").exists()


def test_bad_options_name_the_culprit(tmp_path):
    with pytest.raises(LinkfabError, match="--sheet"):
        B.build(FOURBAR, tmp_path / "x", sheet="big")
    with pytest.raises(LinkfabError, match="--kerf"):
        B.build(FOURBAR, tmp_path / "x", kerf=-1)
    with pytest.raises(LinkfabError, match="unexpected keyword"):
        B.build(FOURBAR, tmp_path / "x", colour="red")
    with pytest.raises(LinkfabError, match=r"part '\w+'.*40x30 mm sheet"):
        B.build(FOURBAR, tmp_path / "x", sheet="40x30", no_check=True, progress=False)
    assert not (tmp_path / "x").exists()


# -- CLI -----------------------------------------------------------------------------------


def test_cli_exit_codes(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["build", str(FOURBAR), "-o", str(out), "--sheet", "300by200"]) == 2
    err = capsys.readouterr().err
    assert "--sheet" in err and "Traceback" not in err and not out.exists()
    assert main(["build", str(FOURBAR), "-o", str(out), "--sheet", "40x30"]) == 2
    assert "does not fit" in capsys.readouterr().err and not out.exists()
    assert main(["build", str(BAD), "-o", str(out)]) == 2
    assert "'Z'" in capsys.readouterr().err and not out.exists()
    assert main(["build", str(LOCKUP), "-o", str(out)]) == 1
    assert "locks up" in capsys.readouterr().err and not out.exists()
    assert main(["build", str(FOURBAR), "-o", str(out), "-v", "--kerf", "0.1"]) == 0
    o = capsys.readouterr()
    assert "time per stage" in o.out and "interference" in o.out and "total" in o.out
    rep = json.loads((out / "report.json").read_text())
    mm = rep["cycle"]["min_margin"]
    assert f"verified: cycle complete (min margin {mm['value']:.3f} at sample {mm['sample']}" in o.out
    assert f"{rep['layering']['count']} layers" in o.out
    parts, hw = (int(v) for v in re.search(
        r"no collisions \((\d+) parts and (\d+) bolt heads and nuts\) over", o.out).groups())
    bolts = [p for p, h in rep["layering"]["pins"].items() if h["hardware_layers"]["below"]]
    assert hw == 2 * len(bolts) > 0 and parts > hw
    assert o.err == ""  # no progress bar when stderr is not a terminal
    assert json.loads((out / "report.json").read_text())["settings"]["kerf"] == 0.1


def test_progress_line_only_when_enabled(capsys):
    p = P.Progress("build x", 4, enabled=True)
    p.update(2, "parts")
    p.close()
    err = capsys.readouterr().err
    assert "build x" in err and "2/4 parts" in err
    q = P.Progress.make(None, "y", 3)  # stderr is captured: not a terminal
    q.update(1)
    assert capsys.readouterr().err == ""


# -- batches -------------------------------------------------------------------------------


def test_build_many_builds_the_rest_and_names_the_broken(tmp_path):
    items = B.build_many([FOURBAR, LOCKUP, BAD, FDM], tmp_path / "out", no_check=True)
    assert [Path(i.design).name for i in items] == [
        "build-fourbar.toml",
        "build-lockup.toml",
        "build-bad.toml",
        "build-fourbar-fdm.toml",
    ]
    assert [i.status for i in items] == ["ok", "failed", "failed", "ok"]
    assert "locks up" in items[1].reason and "build-lockup.toml" in items[1].reason
    assert "build-bad.toml" in items[2].reason and "'Z'" in items[2].reason
    built = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert built == ["batch.log", "build-fourbar", "build-fourbar-fdm"]
    for it in (items[0], items[3]):
        rep = json.loads((Path(it.out_dir) / "report.json").read_text())
        assert it.parts == len(rep["parts"]) and it.layers == rep["layering"]["count"]
    table = B.summary_table(items)
    for head in ("design", "status", "layers", "parts", "time", "reason"):
        assert head in table.splitlines()[0]
    assert "2 of 4 designs built" in table


def test_build_many_refuses_duplicate_stems(tmp_path):
    other = tmp_path / "b"
    other.mkdir()
    dup = other / FOURBAR.name
    dup.write_text(FOURBAR.read_text())
    with pytest.raises(LinkfabError, match="both build into"):
        B.build_many([FOURBAR, dup], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_batch_names_the_failed_design(tmp_path, capsys):
    # (in this process: tests/test_dask.py and README's example run batches on workers)
    out = tmp_path / "many"
    rc = main(["build", str(FOURBAR), str(LOCKUP), str(FDM), "-o", str(out), "--no-check"])
    assert rc == 1
    text = capsys.readouterr().out
    assert "build-lockup.toml" in text and "failed" in text and "2 of 3 designs built" in text
    assert (out / "build-fourbar" / "report.json").is_file()
    assert (out / "build-fourbar-fdm" / "report.json").is_file()
    assert not (out / "build-lockup").exists()


def test_a_verified_design_is_written_as_it_was_verified(jansen, tmp_path):
    res, out, _ = jansen
    again = B.build(res.verified, tmp_path / "again")
    assert again.verified is res.verified and again.layering is res.layering
    assert set(again.files) == set(res.files)
    for k, digest in res.files.items():  # (STEP and DXF headers carry a timestamp)
        assert k.endswith((".step", ".dxf")) or again.files[k] == digest, k
    strip = ("timings", "files")
    assert {k: v for k, v in again.report.items() if k not in strip} == {
        k: v for k, v in res.report.items() if k not in strip}
    with pytest.raises(LinkfabError, match="options it was verified with"):
        B.build(res.verified, tmp_path / "other", kerf=0.3)


def test_python_api_matches_the_interference_contract(jansen):
    res, out, _ = jansen
    assert res.report == json.loads((out / "report.json").read_text())
    assert res.report["interference"] == res.interference.to_dict()
    assert res.report["layering"]["count"] == res.layering.count == 5
    assert res.out_dir == out and set(res.files) == set(res.report["files"])
    for rel, digest in res.files.items():
        assert hashlib.sha256((out / rel).read_bytes()).hexdigest() == digest
    np.testing.assert_array_equal(res.motion.positions, simulate(res.linkage).positions)
    assert [p.name for p in res.parts] == [p["name"] for p in res.report["parts"]]
    assert math.isfinite(res.report["interference"]["min_clearance"]["clearance"])
