"""Export stage: sizes, nesting, DXF/SVG drawings, STEP/STL files, assembly, BOM — each
re-read with an independent reader (ezdxf, xml, build123d import, trimesh)."""

from __future__ import annotations

import csv
import io
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import linkfab
from linkfab.errors import LinkfabError
from linkfab.fabrication import export as X
from linkfab.fabrication import parts as P
from linkfab.layering.assign import pinned_layering

FIX = Path(__file__).parent / "fixtures"


def own_layers(lk):
    """A real Layering with one layer per component, in file order (none is pinned)."""
    assert all(c.layer is None for c in lk.components.values())
    return pinned_layering(lk, linkfab.simulate(lk))


@pytest.fixture(scope="module")
def fourbar():
    # with an N20 gearmotor named: its crank gets the D-shaped hole of the motor's shaft
    path = FIX / "build-fourbar.toml"
    text = path.read_text(encoding="utf-8") + '\n[drive]\nmotor = "n20"\n'
    lk = linkfab.loads(text, source=str(path))
    return lk, P.make_parts(lk, own_layers(lk))


def dxf_entities(path):
    import ezdxf

    msp = ezdxf.readfile(path).modelspace()
    return msp


def flatten(e, tol=1e-3):
    from ezdxf import path as ezpath

    return np.array([(v.x, v.y) for v in ezpath.make_path(e).flattening(tol)])


def bulge_area(e):
    """Exact area enclosed by a closed LWPOLYLINE with bulges: the polygon of its vertices
    plus, per arc, the circular segment between chord and arc (θ = 4·atan|b|)."""
    v = np.array([(x, y, b) for x, y, *_, b in e.get_points("xyb")])
    xy, b = v[:, :2], v[:, 2]
    nxt = np.roll(xy, -1, axis=0)
    signed = 0.5 * np.sum(xy[:, 0] * nxt[:, 1] - nxt[:, 0] * xy[:, 1])
    chord = np.linalg.norm(nxt - xy, axis=1)
    th = 4 * np.arctan(np.abs(b))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(th > 0, chord / (2 * np.sin(th / 2)), 0.0)
    seg = np.sign(b) * r * r / 2 * (th - np.sin(th))
    return abs(signed + seg.sum())


def shoelace(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def inside(poly, q):
    """Point in polygon (ray casting)."""
    x, y = q
    c = False
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            c = not c
    return c


# -- sizes ---------------------------------------------------------------------------------


def test_parse_size():
    assert X.parse_size("300x200", "--sheet") == (300.0, 200.0)
    assert X.parse_size(" 220.5 X 100 ", "--bed") == (220.5, 100.0)
    assert X.parse_size((10, 20), "--bed") == (10.0, 20.0)
    for bad in ("300", "300x", "x200", "axb", "0x100", "300x-2", "1x2x3"):
        with pytest.raises(LinkfabError, match="--sheet"):
            X.parse_size(bad, "--sheet")


# -- nesting -------------------------------------------------------------------------------


def fake_parts(n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        k = int(rng.integers(1, 5))
        pts = rng.uniform(-40, 40, (k, 2)) * rng.uniform(0.2, 1.0)
        prof = P.Profile.around(pts, 4.0)
        out.append(SimpleNamespace(name=f"p{i}", profile=prof))
    return out


def test_nest_places_every_part_inside_without_overlap():
    ps = fake_parts(40)
    sheets = X.nest(ps, (200, 150), grow=0.1)
    assert len(sheets) >= 2  # they cannot all fit on one
    names = [pl.name for sh in sheets for pl in sh.placements]
    assert sorted(names) == sorted(p.name for p in ps)
    for sh in sheets:
        boxes = [pl.cut.bounds for pl in sh.placements]
        for x0, y0, x1, y1 in boxes:
            assert x0 >= X.SHEET_MARGIN - 1e-9 and y0 >= X.SHEET_MARGIN - 1e-9
            assert x1 <= 200 - X.SHEET_MARGIN + 1e-9 and y1 <= 150 - X.SHEET_MARGIN + 1e-9
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                apart = max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3])
                assert apart >= X.SHEET_GAP - 1e-9
    # a placement is a rigid motion of the part: areas and hole distances are kept
    by = {p.name: p for p in ps}
    for sh in sheets:
        for pl in sh.placements:
            assert pl.profile.area == pytest.approx(by[pl.name].profile.area, rel=1e-12)
            c, s = math.cos(pl.angle), math.sin(pl.angle)
            want = by[pl.name].profile.points @ np.array([[c, s], [-s, c]]) + pl.shift
            assert np.allclose(pl.profile.points, want)


def test_nest_refuses_a_part_larger_than_the_sheet():
    big = SimpleNamespace(
        name="long-bar", profile=P.Profile.around(np.array([[0.0, 0.0], [400.0, 0.0]]), 4.0)
    )
    with pytest.raises(LinkfabError, match=r"'long-bar'.*300x200"):
        X.nest([big], (300, 200))
    # a part too long for the sheet's sides still fits on its diagonal
    diag = SimpleNamespace(
        name="d", profile=P.Profile.around(np.array([[0.0, 0.0], [320.0, 0.0]]), 4.0)
    )
    (sheet,) = X.nest([diag], (300, 200))
    x0, y0, x1, y1 = sheet.placements[0].cut.bounds
    assert x1 - x0 <= 300 - 2 * X.SHEET_MARGIN and y1 - y0 <= 200 - 2 * X.SHEET_MARGIN


# -- DXF and SVG ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def laser_sheet(fourbar, tmp_path_factory):
    lk, ps = fourbar
    kerf = lk.fabrication.kerf
    (sheet,) = X.nest(ps.flat, (300, 200), grow=kerf / 2)
    labels = {
        pl.name: X.place_label(pl.profile, X.label_text(ps[pl.name])) for pl in sheet.placements
    }
    d = tmp_path_factory.mktemp("sheet")
    X.write_dxf(sheet, labels, d / "s.dxf")
    X.write_svg(sheet, labels, d / "s.svg")
    return sheet, labels, d


def test_dxf_outlines_holes_and_labels(fourbar, laser_sheet):
    lk, ps = fourbar
    sheet, _labels, d = laser_sheet
    kerf = lk.fabrication.kerf
    msp = dxf_entities(d / "s.dxf")
    outlines = [e for e in msp.query("LWPOLYLINE") if e.dxf.layer == "OUTLINE"]
    assert all(e.closed for e in outlines)
    assert len(outlines) == len(ps.flat)
    polys = [flatten(e) for e in outlines]
    circles = [e for e in msp.query("CIRCLE")]
    dholes = [e for e in msp.query("LWPOLYLINE") if e.dxf.layer == "HOLES"]
    assert all(e.dxf.layer == "HOLES" for e in circles)
    # every hole lies inside exactly one outline; count them per part
    per_part = [0] * len(polys)
    # pin holes, and the motor mount's screw holes in the frame (each less the kerf)
    radii = {round(h.diameter / 2 - kerf / 2, 9) for p in ps.flat for h in p.profile.holes
             if h.flat is None}
    assert round(lk.fabrication.hole_diameter / 2 - kerf / 2, 9) in radii
    for c in circles:
        assert round(c.dxf.radius, 9) in radii
        owners = [i for i, p in enumerate(polys) if inside(p, (c.dxf.center.x, c.dxf.center.y))]
        assert len(owners) == 1
        per_part[owners[0]] += 1
    by_area = {}
    for i, pl in enumerate(sheet.placements):
        # match drawing and placement by area: the outline encloses the kerf-grown profile
        grown = P.Profile(pl.profile.points, pl.profile.radius + kerf / 2)
        by_area[pl.name] = grown.area
    for i, (poly, e) in enumerate(zip(polys, outlines)):
        area = bulge_area(e)
        assert shoelace(poly) == pytest.approx(area, rel=1e-3)  # the flattening agrees
        name = min(by_area, key=lambda n: abs(by_area[n] - area))
        assert area == pytest.approx(by_area[name], rel=1e-9)
        prof = ps[name].profile
        round_holes = sum(h.flat is None for h in prof.holes)
        assert per_part[i] == round_holes, name
    # one D-shaped hole: the crank's motor shaft
    assert len(dholes) == 1 and dholes[0].closed
    assert len(list(msp.query("TEXT"))) == len(ps.flat)
    assert {t.dxf.text for t in msp.query("TEXT")} == {X.label_text(p) for p in ps.flat}
    assert all(t.dxf.layer == "ENGRAVE" for t in msp.query("TEXT"))
    # no two outlines overlap: their bounding boxes are apart
    boxes = [(p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()) for p in polys]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            a, b = boxes[i], boxes[j]
            assert max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3]) > 0


def test_kerf_makes_the_cut_nominal(fourbar, laser_sheet):
    """The beam removes kerf/2 on each side of the drawn line: the outline drawn kerf/2
    outside and the holes kerf/2 inside give a bar of exactly bar_width and holes of
    exactly pin_diameter + clearance."""
    lk, _ps = fourbar
    sheet, _, _d = laser_sheet
    kerf, fab = lk.fabrication.kerf, lk.fabrication
    pl = next(p for p in sheet.placements if p.name == "rocker")
    x0, y0, x1, y1 = pl.cut.bounds
    L = np.linalg.norm(lk.initial[lk.joint_index("B")] - lk.initial[lk.joint_index("O4")])
    short, long = sorted((x1 - x0, y1 - y0))  # the rocker lies along x or along y
    assert short == pytest.approx(fab.bar_width + kerf)
    assert long == pytest.approx(L + fab.bar_width + kerf)
    assert pl.cut.holes[0].diameter + kerf == pytest.approx(fab.hole_diameter)


def test_labels_stay_on_their_part(laser_sheet):
    sheet, labels, _ = laser_sheet
    for pl in sheet.placements:
        lb = labels[pl.name]
        assert pl.profile.boundary_distance(lb.at) >= lb.height / 2 - 1e-9
        for h in pl.profile.holes:
            assert math.dist(lb.at, h.center) >= h.radius + lb.height / 2 - 1e-9


def test_svg_layers_and_shapes(fourbar, laser_sheet):
    lk, ps = fourbar
    sheet, _, d = laser_sheet
    root = ET.parse(d / "s.svg").getroot()
    ns = {"s": "http://www.w3.org/2000/svg"}
    assert root.get("viewBox") == "0 0 300 200" and root.get("width") == "300mm"
    groups = {g.get("id"): g for g in root.findall("s:g", ns)}
    assert set(groups) == {"HOLES", "OUTLINE", "ENGRAVE"}
    assert len(groups["OUTLINE"].findall("s:path", ns)) == len(ps.flat)
    n_round = sum(h.flat is None for p in ps.flat for h in p.profile.holes)
    circles = groups["HOLES"].findall("s:circle", ns)
    assert len(circles) == n_round
    assert len(groups["HOLES"].findall("s:path", ns)) == 1
    want_r = sorted(h.diameter / 2 for pl in sheet.placements  # the cut: less the kerf
                    for h in pl.cut.holes if h.flat is None)
    assert round(lk.fabrication.hole_diameter / 2 - lk.fabrication.kerf / 2, 9) in {
        round(r, 9) for r in want_r}
    assert sorted(float(c.get("r")) for c in circles) == pytest.approx(want_r, abs=1e-4)
    # SVG y points down: a hole at design y sits at 200 - y
    cy = sorted(200 - float(c.get("cy")) for c in circles)
    want = sorted(h.center[1] for pl in sheet.placements for h in pl.cut.holes if h.flat is None)
    assert cy == pytest.approx(want, abs=1e-3)
    assert len(groups["ENGRAVE"].findall("s:text", ns)) == len(ps.flat)
    # every outline arc, decoded by the SVG spec (endpoint to centre, F.6.5), is centred on
    # a hull vertex of its part: the large-arc and sweep flags are right in flipped y
    vertices = {
        (round(x, 3), round(200 - y, 3)) for pl in sheet.placements for x, y in pl.cut.points
    }
    n_arcs = 0
    for path in groups["OUTLINE"].findall("s:path", ns):
        toks = re.findall(r"[MLAZ]|-?[\d.]+", path.get("d").replace(",", " "))
        i, cur = 0, None
        while i < len(toks):
            if toks[i] in "ML":
                cur = (float(toks[i + 1]), float(toks[i + 2]))
                i += 3
            elif toks[i] == "A":
                r, fa, fs = float(toks[i + 1]), int(toks[i + 4]), int(toks[i + 5])
                end = (float(toks[i + 6]), float(toks[i + 7]))
                c = svg_arc_center(cur, end, r, fa, fs)
                assert (round(c[0], 3), round(c[1], 3)) in vertices
                cur, i, n_arcs = end, i + 8, n_arcs + 1
            else:
                i += 1
    assert n_arcs >= sum(len(pl.cut.points) for pl in sheet.placements)


def svg_arc_center(p1, p2, r, large, sweep):
    """Centre of an SVG circular arc from its endpoints and flags (SVG 1.1, F.6.5)."""
    dx, dy = (p1[0] - p2[0]) / 2, (p1[1] - p2[1]) / 2
    k = math.sqrt(max(0.0, (r * r - dx * dx - dy * dy) / (dx * dx + dy * dy)))
    k = -k if large == sweep else k
    return k * dy + (p1[0] + p2[0]) / 2, -k * dx + (p1[1] + p2[1]) / 2


# -- STEP, STL, assembly -------------------------------------------------------------------


def test_step_and_stl_round_trip(fourbar, tmp_path):
    import build123d as bd
    import trimesh

    _, ps = fourbar
    for p in (ps["coupler"], ps["crank"], ps["pin-O4"], ps["spacer-O4-1"]):
        flat = X.flat_solid(p)
        X.write_step(flat, tmp_path / f"{p.name}.step")
        X.write_stl(flat, tmp_path / f"{p.name}.stl")
        back = bd.import_step(tmp_path / f"{p.name}.step")
        solids = back.solids()
        assert len(solids) == 1 and solids[0].is_valid
        assert back.volume == pytest.approx(p.volume, rel=1e-6)
        bb = back.bounding_box()
        assert bb.min.Z == pytest.approx(0.0, abs=1e-9)  # lying flat on the bed
        assert bb.max.Z == pytest.approx(p.z[1] - p.z[0], abs=1e-6)
        m = trimesh.load(tmp_path / f"{p.name}.stl", force="mesh")
        assert m.is_volume
        assert m.volume == pytest.approx(p.volume, rel=2e-3)


def test_assembly_places_parts_at_a_pose(fourbar, tmp_path):
    import build123d as bd

    lk, ps = fourbar
    m = linkfab.simulate(lk)
    pose = m.positions[9]  # not the initial pose: every part must move
    asm = X.assembly(ps, lk, pose, "test")
    X.write_step(asm, tmp_path / "a.step")
    back = bd.import_step(tmp_path / "a.step")
    kids = {c.label: c for c in back.children}
    assert set(kids) == set(ps.names)
    fab = lk.fabrication
    for p in ps:
        bb = kids[p.name].bounding_box()
        assert (bb.min.Z, bb.max.Z) == pytest.approx(p.z, abs=1e-6)
    # the rocker's hole centres follow the joints O4 and B of that pose
    from test_parts import concave_cylinders

    got = {(round(h[1], 4), round(h[2], 4)) for h in concave_cylinders(kids["rocker"])}
    want = {
        (round(pose[lk.joint_index(j)][0], 4), round(pose[lk.joint_index(j)][1], 4))
        for j in ("O4", "B")
    }
    assert got == want
    pin = kids["pin-B"].bounding_box().center()
    assert (pin.X, pin.Y) == pytest.approx(tuple(pose[lk.joint_index("B")]), abs=1e-6)
    # colours: components by layer, distinct on distinct layers
    cols = {
        p.layer: tuple(round(v, 3) for v in tuple(kids[p.name].color)[:3]) for p in ps.components
    }
    assert len(set(cols.values())) == len(cols)
    assert fab.process == "laser"


def test_print_plate_is_watertight_and_on_the_bed(tmp_path):
    import trimesh

    lk = linkfab.load(FIX / "build-fourbar-fdm.toml")
    ps = P.make_parts(lk, own_layers(lk))
    meshes = {}
    for p in ps.flat:
        X.write_stl(X.flat_solid(p), tmp_path / f"{p.name}.stl")
        meshes[p.name] = trimesh.load(tmp_path / f"{p.name}.stl", force="mesh")
    (bed,) = X.nest(ps.flat, (220, 220))
    X.write_plate_stl(bed, meshes, tmp_path / "plate.stl")
    m = trimesh.load(tmp_path / "plate.stl", force="mesh")
    assert m.is_volume
    assert m.volume == pytest.approx(sum(p.volume for p in ps.flat), rel=2e-3)
    lo, hi = m.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-6) and hi[2] == pytest.approx(
        lk.fabrication.thickness
    )
    assert lo[0] >= 0 and lo[1] >= 0 and hi[0] <= 220 and hi[1] <= 220
    bodies = m.split(only_watertight=True)
    assert len(bodies) == len(ps.flat)


# -- BOM -----------------------------------------------------------------------------------


def test_bom_lists_every_part_and_the_hardware(fourbar):
    _, ps = fourbar
    rows = list(csv.DictReader(io.StringIO(X.bom_csv(ps))))
    assert tuple(rows[0]) == X.BOM_COLUMNS
    part_rows = [r for r in rows if r["description"] != "purchased"]
    assert [r["part"] for r in part_rows] == list(ps.names)  # the motor and its screws too
    for r in part_rows:
        p = ps[r["part"]]
        assert int(r["quantity"]) == p.quantity and r["kind"] == p.kind
        assert r["material"] == p.material
        if p.flat:
            assert float(r["thickness"]) == p.thickness
            if p.kind == "bar":  # overall length: centre distance + bar width
                lk_ = linkfab.load(FIX / "build-fourbar.toml")
                a, b = (lk_.initial[lk_.joint_index(j)] for j in lk_.components[p.component].joints)
                want = np.linalg.norm(a - b) + lk_.fabrication.bar_width
                assert float(r["length"]) == pytest.approx(want, abs=0.01)
        else:
            assert float(r["length"]) == pytest.approx(p.length, abs=0.005)
    hw = {r["part"]: int(r["quantity"]) for r in rows if r["kind"] == "hardware"}
    pins = [p for p in ps if p.kind == "pin"]
    assert sum(n for k, n in hw.items() if "bolt" in k) == len(pins)
    assert hw["M3 locknut DIN 985"] == len(pins)
    assert hw["M3 washer DIN 125"] == 2 * len(pins)
    assert hw["N20 micro gearmotor (12 mm gearbox)"] == 1  # the [drive] motor
