"""`linkfab coupon`: the calibration coupon's files re-read with independent readers:
the DXF with ezdxf (one circle per pin clearance of radius (pin + clearance − kerf)/2,
one D-outline per shaft clearance of the right size, a label under every hole), the SVG
with xml.etree (every label, the same holes), the STL with trimesh (watertight, the
plate's area minus its holes times the thickness, plus the test pins for fdm), the
legend and report.json; bad input refused with one line, exit 2, nothing written."""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from linkfab.cli.main import main
from linkfab.fabrication import coupon as C
from linkfab.pipeline import outdir

pytestmark = pytest.mark.xdist_group("test_coupon")  # its module fixtures are built once

PIN, KERF, T = 3.0, 0.15, 3.0
CLEARANCES = [round(-0.1 + 0.05 * k, 6) for k in range(13)]  # the default -0.1:0.5:0.05
SHAFTS = [0.0, 0.1, 0.2, 0.3]  # the default 0:0.3:0.1
SVG = "{http://www.w3.org/2000/svg}"


def run(out: Path, *args: str) -> int:
    return main(["coupon", "-o", str(out), *args])


@pytest.fixture(scope="module")
def laser(tmp_path_factory):
    out = tmp_path_factory.mktemp("coupon") / "laser"
    assert run(out) == 0
    return out


@pytest.fixture(scope="module")
def fdm(tmp_path_factory):
    out = tmp_path_factory.mktemp("coupon") / "fdm"
    assert run(out, "--process", "fdm", "--thickness", "2.4") == 0
    return out


def entities(path: Path, kind: str, layer: str) -> list:
    import ezdxf

    msp = ezdxf.readfile(path).modelspace()
    return [e for e in msp.query(kind) if e.dxf.layer == layer]


def extent(e) -> tuple[np.ndarray, np.ndarray]:
    from ezdxf import path as ezpath

    P = np.array([(v.x, v.y) for v in ezpath.make_path(e).flattening(1e-4)])
    return P.min(axis=0), P.max(axis=0)


def d_hole_area(D: float, across: float) -> float:
    """Area of a D of diameter D cut by a flat `across` from the round side."""
    r, f = D / 2, across - D / 2  # the flat's distance from the centre
    return math.pi * r * r - (r * r * math.acos(f / r) - f * math.sqrt(r * r - f * f))


def plate_area_without_holes(out: Path) -> float:
    """The plate's area from report.json's bounds: a rectangle with rounded corners
    (radius CORNER) and the top-left corner cut by a chamfer of CHAMFER on the centres."""
    x0, y0, x1, y1 = json.loads((out / "report.json").read_text())["coupon"]["plate_bounds"]
    r, ch = C.CORNER, C.CHAMFER
    w, h = x1 - x0, y1 - y0
    # the rounded rectangle less what the chamfer takes off one rounded corner: the
    # hull of the corner centres loses the triangle ch²/2, the rim along the two cut
    # sides (2·ch·r) is replaced by the rim along the chamfer (ch·√2·r), and the corner
    # arc of angle 90° becomes two of 45° (the same area)
    return w * h - (4 - math.pi) * r * r - ch * ch / 2 - 2 * ch * r + ch * math.sqrt(2) * r


# -- laser -----------------------------------------------------------------------------------


def test_dxf_has_one_circle_per_clearance_at_the_kerf_compensated_radius(laser):
    circles = sorted(entities(laser / "coupon.dxf", "CIRCLE", "HOLES"),
                     key=lambda e: e.dxf.center.x)
    assert len(circles) == len(CLEARANCES)
    for e, c in zip(circles, CLEARANCES):
        assert e.dxf.radius == pytest.approx((PIN + c - KERF) / 2, abs=1e-9)
    ys = {round(e.dxf.center.y, 9) for e in circles}
    assert len(ys) == 1  # one row
    xs = np.diff([e.dxf.center.x for e in circles])
    assert np.allclose(xs, xs[0]) and xs[0] > PIN + CLEARANCES[-1]  # an even pitch


def test_dxf_d_holes_measure_shaft_plus_clearance_minus_kerf(laser):
    ds = sorted(entities(laser / "coupon.dxf", "LWPOLYLINE", "HOLES"),
                key=lambda e: extent(e)[0][0])
    assert len(ds) == len(SHAFTS)
    for e, c in zip(ds, SHAFTS):
        assert e.closed
        lo, hi = extent(e)
        assert hi[0] - lo[0] == pytest.approx(3.0 + c - KERF, abs=1e-3)  # across the round
        assert hi[1] - lo[1] == pytest.approx(2.5 + c - KERF, abs=1e-3)  # across the flat


def test_dxf_outline_is_the_plate_grown_by_half_the_kerf(laser):
    (outline,) = entities(laser / "coupon.dxf", "LWPOLYLINE", "OUTLINE")
    assert outline.closed
    lo, hi = extent(outline)
    x0, y0, x1, y1 = json.loads((laser / "report.json").read_text())["coupon"]["plate_bounds"]
    assert lo == pytest.approx([x0 - KERF / 2, y0 - KERF / 2], abs=1e-3)
    assert hi == pytest.approx([x1 + KERF / 2, y1 + KERF / 2], abs=1e-3)
    for e in entities(laser / "coupon.dxf", "CIRCLE", "HOLES"):  # every hole inside
        c = np.array([e.dxf.center.x, e.dxf.center.y])
        assert (c - e.dxf.radius > lo + 2).all() and (c + e.dxf.radius < hi - 2).all()


def test_dxf_labels_every_hole_with_its_clearance_under_it(laser):
    texts = entities(laser / "coupon.dxf", "TEXT", "ENGRAVE")
    dxf = laser / "coupon.dxf"
    holes = [(e.dxf.center.x, e.dxf.center.y - e.dxf.radius, e.dxf.radius)
             for e in entities(dxf, "CIRCLE", "HOLES")]
    holes += [(float(lo[0] + hi[0]) / 2, float(lo[1]), None)
              for lo, hi in map(extent, entities(dxf, "LWPOLYLINE", "HOLES"))]
    seen = []
    for x, bottom, r in holes:
        below = [t for t in texts if t.dxf.align_point.x == pytest.approx(x, abs=1e-6)
                 and t.dxf.align_point.y + t.dxf.height / 2 < bottom]
        t = max(below, key=lambda t: t.dxf.align_point.y)  # the nearest text under it
        assert t.dxf.height >= 1.5
        if r is not None:  # a pin hole: its label is its clearance
            c = 2 * r + KERF - PIN
            assert t.dxf.text == f"{c:+.2f}"
        seen.append(t.dxf.text)
    assert seen[: len(CLEARANCES)] == [f"{c:+.2f}" for c in CLEARANCES]
    assert sorted(seen[len(CLEARANCES):]) == [f"{c:+.2f}" for c in SHAFTS]
    assert len(texts) == len(CLEARANCES) + len(SHAFTS) + 1  # and the title
    assert any(t.dxf.text.startswith("PIN 3") and "KERF 0.15" in t.dxf.text for t in texts)


def test_svg_parses_and_carries_every_label_and_hole(laser):
    root = ET.parse(laser / "coupon.svg").getroot()
    assert root.get("width").endswith("mm")
    texts = [t.text for t in root.iter(f"{SVG}text")]
    for c in CLEARANCES + SHAFTS:
        assert f"{c:+.2f}" in texts
    assert len(texts) == len(CLEARANCES) + len(SHAFTS) + 1
    radii = sorted(float(c.get("r")) for c in root.iter(f"{SVG}circle"))
    assert radii == pytest.approx(sorted((PIN + c - KERF) / 2 for c in CLEARANCES), abs=1e-4)
    groups = {g.get("id"): g for g in root.iter(f"{SVG}g")}
    assert len(list(groups["ENGRAVE"])) == len(texts)


def test_stl_is_watertight_and_encloses_plate_minus_holes(laser):
    import trimesh

    m = trimesh.load(laser / "coupon.stl", force="mesh")
    assert m.is_watertight
    holes = sum(math.pi * (PIN + c) ** 2 / 4 for c in CLEARANCES)
    holes += sum(d_hole_area(3.0 + c, 2.5 + c) for c in SHAFTS)
    want = (plate_area_without_holes(laser) - holes) * T
    assert m.volume == pytest.approx(want, rel=0.005)
    rep = json.loads((laser / "report.json").read_text())["coupon"]
    assert rep["volume_mm3"] == pytest.approx(want, rel=1e-7)  # the exact profile agrees
    x0, y0, x1, y1 = rep["plate_bounds"]  # the same frame as the drawings
    assert m.bounds[0] == pytest.approx([x0, y0, 0.0], abs=0.02)
    assert m.bounds[1] == pytest.approx([x1, y1, T], abs=0.02)


def test_legend_lists_each_hole_where_the_dxf_has_it(laser):
    text = (laser / "coupon.txt").read_text()
    rows = re.findall(r"^\s+([+-]\d\.\d\d)\s+(-?\d\.\d{3})\s+(\d+\.\d{3})\s+(\d+\.\d{3})"
                      r"\s+(\d+\.\d\d)\s+(\d+\.\d\d)", text, flags=re.MULTILINE)
    assert len(rows) == len(CLEARANCES) + len(SHAFTS)
    circles = {(round(e.dxf.center.x, 2), round(e.dxf.center.y, 2)): e.dxf.radius
               for e in entities(laser / "coupon.dxf", "CIRCLE", "HOLES")}
    for label, c, hole, cut, x, y in rows[: len(CLEARANCES)]:
        assert float(hole) == pytest.approx(PIN + float(c))
        assert float(cut) == pytest.approx(PIN + float(c) - KERF)
        assert circles[(float(x), float(y))] == pytest.approx(float(cut) / 2, abs=1e-3)
        assert label == f"{float(c):+.2f}"
    assert "kerf 0.15" in text and "clearance" in text


def test_report_lists_every_file_by_its_hash(laser):
    rep = json.loads((laser / "report.json").read_text())
    assert set(rep["files"]) == {"coupon.dxf", "coupon.svg", "coupon.stl", "coupon.txt"}
    for name, f in rep["files"].items():
        assert f["sha256"] == outdir.sha256(laser / name)
    assert sorted(p.name for p in laser.iterdir()) == sorted([*rep["files"], "report.json"])
    assert [h["clearance"] for h in rep["coupon"]["holes"]] == CLEARANCES + SHAFTS


# -- fdm ---------------------------------------------------------------------------------------


def test_fdm_holes_are_nominal_and_the_pins_stand_beside_the_plate(fdm):
    import trimesh

    circles = entities(fdm / "coupon.dxf", "CIRCLE", "HOLES")
    assert sorted(e.dxf.radius for e in circles) == pytest.approx(
        sorted((PIN + c) / 2 for c in CLEARANCES))  # no kerf
    pins = entities(fdm / "coupon.dxf", "LWPOLYLINE", "OUTLINE")[1:]
    assert len(pins) == len(CLEARANCES)  # a matching set: one per pin hole
    for e in pins:
        lo, hi = extent(e)
        assert hi - lo == pytest.approx([PIN, PIN], abs=1e-3)

    m = trimesh.load(fdm / "coupon.stl", force="mesh")
    assert m.is_watertight
    bodies = m.split(only_watertight=True)
    assert len(bodies) == 1 + len(CLEARANCES)
    rep = json.loads((fdm / "report.json").read_text())["coupon"]
    length = max(3 * 2.4, 6.0)
    holes = sum(math.pi * (PIN + c) ** 2 / 4 for c in CLEARANCES)
    holes += sum(d_hole_area(3.0 + c, 2.5 + c) for c in SHAFTS)
    plate = (plate_area_without_holes(fdm) - holes) * 2.4
    pins_v = len(CLEARANCES) * math.pi * PIN**2 / 4 * length
    assert m.volume == pytest.approx(plate + pins_v, rel=0.005)
    y0 = rep["plate_bounds"][1]
    tall = [b for b in bodies if b.bounds[1][2] > 2.4 + 1e-6]
    assert len(tall) == len(CLEARANCES)
    for b in tall:  # each a pin of the nominal diameter, below the plate, not touching it
        assert b.bounds[1][:2] - b.bounds[0][:2] == pytest.approx([PIN, PIN], abs=0.02)
        assert b.bounds[1][2] == pytest.approx(length, abs=1e-6)
        assert b.bounds[1][1] < y0
    assert "FDM" in " ".join(t.dxf.text for t in entities(fdm / "coupon.dxf", "TEXT",
                                                           "ENGRAVE"))


def test_options_change_the_holes(tmp_path, capsys):
    out = tmp_path / "c"
    assert run(out, "--pin-diameter", "4", "--clearances", "0:0.02:0.005",
               "--shaft-clearances", "none", "--kerf", "0.1", "--thickness", "6") == 0
    circles = sorted(entities(out / "coupon.dxf", "CIRCLE", "HOLES"),
                     key=lambda e: e.dxf.center.x)
    cs = [0.0, 0.005, 0.01, 0.015, 0.02]
    assert [e.dxf.radius for e in circles] == pytest.approx([(4 + c - 0.1) / 2 for c in cs])
    assert not entities(out / "coupon.dxf", "LWPOLYLINE", "HOLES")  # no D-holes
    texts = {t.dxf.text for t in entities(out / "coupon.dxf", "TEXT", "ENGRAVE")}
    assert {"+0.000", "+0.005", "+0.010", "+0.015", "+0.020"} <= texts  # 3 decimals
    assert "5 pin holes" in capsys.readouterr().out


def test_a_second_run_replaces_the_coupon_but_not_a_users_folder(tmp_path, capsys):
    out = tmp_path / "c"
    assert run(out, "--clearances", "0:0.1:0.05") == 0
    assert run(out, "--clearances", "0:0.2:0.05") == 0  # its own earlier coupon: replaced
    assert len(entities(out / "coupon.dxf", "CIRCLE", "HOLES")) == 5
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    capsys.readouterr()
    assert run(mine) == 2
    err = capsys.readouterr().err
    assert err.startswith("linkfab: error:") and err.count("\n") == 1
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


def test_a_failed_write_leaves_nothing(tmp_path, monkeypatch, capsys):
    def broken(c, path):
        path.write_bytes(b"half")
        raise RuntimeError("mesher gave up")

    monkeypatch.setattr(C, "write_stl", broken)
    out = tmp_path / "c"
    assert run(out) == 3
    err = capsys.readouterr().err
    assert "coupon.stl" in err and "mesher gave up" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, words", [
    (["--clearances", "0.5:0.1:0.05"], "empty"),
    (["--clearances", "nan:0.5:0.05"], "finite"),
    (["--clearances=-0.1:inf:0.05"], "finite"),
    (["--clearances", "0:0.5:0"], "step must be > 0"),
    (["--clearances", "0:10:0.001"], "at most 40"),
    (["--clearances", "0:0.01:0.0005"], "micrometres"),
    (["--clearances", "abc"], "FROM:TO:STEP"),
    (["--clearances=-3.5"], "every hole must be larger than 0"),
    (["--clearances=-2.9"], "kerf"),  # 0.1 mm hole, closed by the 0.15 kerf
    (["--pin-diameter=-3"], "--pin-diameter"),
    (["--pin-diameter", "0"], "--pin-diameter"),
    (["--pin-diameter", "inf"], "--pin-diameter"),
    (["--pin-diameter", "40"], "does not fit on the 300x200 mm sheet"),
    (["--sheet", "60x20"], "does not fit"),
    (["--process", "fdm", "--bed", "50x50"], "does not fit on the 50x50 mm bed"),
    (["--shaft-diameter=-1"], "--shaft-diameter"),
    (["--shaft-flat", "1.4"], "--shaft-flat"),
    (["--shaft-flat", "3"], "--shaft-flat"),
    (["--thickness", "0"], "--thickness"),
    (["--thickness", "1000"], "--thickness"),
    (["--kerf=-0.1"], "--kerf"),
    (["--kerf", "nan"], "--kerf"),
    (["--process", "cnc"], "laser or fdm"),
    (["--clearances", "none", "--shaft-clearances", "none"], "no holes"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, words):
    out = tmp_path / "sub" / "c"
    assert run(out, *args) == 2
    err = capsys.readouterr().err
    assert err.startswith("linkfab: error:") and err.count("\n") == 1, err
    assert words in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_kerf_for_fdm_is_noted_not_used(tmp_path, capsys):
    spec = C.make_coupon(C.CouponSpec(process="fdm", kerf=0.3))
    assert spec.grow == 0.0
    assert all(h.cut == h.hole for h in spec.holes)
    out = tmp_path / "c"
    assert run(out, "--process", "fdm", "--kerf", "0.3", "--shaft-clearances", "none",
               "--clearances", "0.1") == 0
    assert "note: the coupon is made for fdm: --kerf does not apply" in capsys.readouterr().err
    (e,) = entities(out / "coupon.dxf", "CIRCLE", "HOLES")
    assert e.dxf.radius == pytest.approx(3.1 / 2)


def test_parse_range_values():
    assert C.parse_range("-0.1:0.5:0.05", "x") == tuple(CLEARANCES)
    assert C.parse_range("0.2", "x") == (0.2,)
    assert C.parse_range("0:0.3:0.1", "x") == (0.0, 0.1, 0.2, 0.3)
    assert C.parse_range("0:0.25:0.1", "x") == (0.0, 0.1, 0.2)  # up to TO, inclusive
    assert C.parse_range("none", "x") == ()
    assert "-0" not in C.clearance_text(C.parse_range("-0.1:0:0.1", "x")[1], 2)
