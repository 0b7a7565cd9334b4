"""Parts stage: solids, holes, layers, pins and spacers, against independent geometry.

A stand-in layering (every component on its own layer, in file order) keeps these
tests independent of the layering stage and makes pins cross empty layers (spacers).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import linkfab
from linkfab.errors import DesignError
from linkfab.fabrication import parts as P
from linkfab.layering.assign import pinned_layering

FIX = Path(__file__).parent / "fixtures"
ROOT = Path(__file__).resolve().parents[1]


def own_layers(lk):
    """A real Layering with component i on layer i (none is pinned): pins span their
    components' layers."""
    assert all(c.layer is None for c in lk.components.values())
    return pinned_layering(lk, linkfab.simulate(lk))


@pytest.fixture(scope="module")
def fourbar():
    lk = linkfab.load(FIX / "build-fourbar.toml")
    return lk, own_layers(lk), P.make_parts(lk, own_layers(lk))


def concave_cylinders(solid):
    """(diameter, x, y) of every hole-like (concave) cylindrical face of a solid."""
    import build123d as bd

    out = []
    for f in solid.faces().filter_by(bd.GeomType.CYLINDER):
        ax = f.axis_of_rotation
        p = f.position_at(0.5, 0.5)
        n = f.normal_at(p)
        foot = ax.position + ax.direction * (p - ax.position).dot(ax.direction)
        if n.dot(p - foot) < 0:
            out.append((2 * f.radius, foot.X, foot.Y))
    return sorted(out, key=lambda h: (round(h[1], 6), round(h[2], 6)))


def rounded_hull_area(points, r, n=20000):
    """Independent area of the convex hull of `points` grown by r: hull of many points
    sampled on circles of radius r around each point (relative error ~1e-7)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = r * np.stack([np.cos(t), np.sin(t)], 1)
    cloud = (np.asarray(points, float)[:, None, :] + ring[None]).reshape(-1, 2)
    return ConvexHull(cloud).volume


def test_kinds_names_and_layers(fourbar):
    lk, lay, ps = fourbar
    kinds = {p.name: p.kind for p in ps}
    assert kinds == {
        "ground": "frame",
        "crank": "crank",
        "coupler": "plate",
        "rocker": "bar",
        "shaft-O2": "shaft",
        "pin-O4": "pin",
        "pin-A": "pin",
        "pin-B": "pin",
        "spacer-O4-1": "spacer",
        "spacer-O4-2": "spacer",
    }
    fab = lk.fabrication
    for p in ps:
        bb = p.solid.bounding_box()
        z0 = p.layers[0] * (fab.thickness + fab.layer_gap)
        z1 = p.layers[1] * (fab.thickness + fab.layer_gap) + fab.thickness
        assert (bb.min.Z, bb.max.Z) == pytest.approx((z0, z1), abs=1e-9), p.name
        assert p.z == pytest.approx((z0, z1))
        assert p.solid.is_valid
        assert p.solid.label == p.name
    for c, L in lay.layer.items():
        assert ps[c].layer == L and ps[c].component == c and ps[c].joint is None


def test_component_volumes_match_independent_areas(fourbar):
    lk, _, ps = fourbar
    fab = lk.fabrication
    hole = math.pi * (fab.hole_diameter / 2) ** 2
    for c in ("coupler", "rocker"):
        pts = [lk.initial[lk.joint_index(j)] for j in lk.components[c].joints]
        n_holes = sum(j in lk.pins for j in lk.components[c].joints)
        want = (rounded_hull_area(pts, fab.bar_width / 2) - n_holes * hole) * fab.thickness
        assert ps[c].solid.volume == pytest.approx(want, rel=1e-6)
        assert ps[c].volume == pytest.approx(want, rel=1e-6)
    # the rocker is a stadium: 2·r·L + π r² minus two holes
    L = np.linalg.norm(lk.initial[lk.joint_index("B")] - lk.initial[lk.joint_index("O4")])
    r = fab.bar_width / 2
    assert ps["rocker"].solid.volume == pytest.approx(
        (2 * r * L + math.pi * r * r - 2 * hole) * fab.thickness, rel=1e-9
    )


def test_holes_sit_at_pin_joints_with_clearance(fourbar):
    lk, _, ps = fourbar
    d = lk.fabrication.pin_diameter + lk.fabrication.clearance
    xy = {j: lk.initial[lk.joint_index(j)] for j in lk.joint_names}
    # the coupler point P is on one component only: no hole there
    got = concave_cylinders(ps["coupler"].solid)
    assert len(got) == 2
    for (dia, x, y), j in zip(got, ("A", "B")):
        assert dia == pytest.approx(d, abs=1e-9)
        assert (x, y) == pytest.approx(tuple(xy[j]), abs=1e-9)
    got = concave_cylinders(ps["rocker"].solid)
    assert {(round(h[1], 6), round(h[2], 6)) for h in got} == {
        (round(xy[j][0], 6), round(xy[j][1], 6)) for j in ("B", "O4")
    }
    assert [h[0] for h in got] == pytest.approx([d, d], abs=1e-9)


def test_crank_hole_fits_the_shaft_of_no_named_motor(fourbar):
    """Without [drive] motor the shaft is a round 3 mm one: the crank's hole is round,
    3 + shaft_clearance; the frame lets the shaft run free (3 + clearance)."""
    lk, _, ps = fourbar
    fab = lk.fabrication
    holes = sorted(concave_cylinders(ps["crank"].solid))
    assert [h[0] for h in holes] == pytest.approx(sorted([3.0 + fab.shaft_clearance,
                                                           fab.hole_diameter]))
    frame = {h.joint: h for h in ps["ground"].profile.holes if h.joint}
    assert frame["O2"].diameter == pytest.approx(3.0 + fab.clearance) and frame["O2"].flat is None
    assert "round shaft" in ps["shaft-O2"].description and "[drive]" in ps["shaft-O2"].description


@pytest.mark.parametrize("motor,d,af,flat", [("n20", 3.0, 2.5, 2.5 - 1.5),
                                             ("tt", 5.4, 3.7, 3.7 / 2)])
def test_crank_has_the_motor_shafts_d_hole(motor, d, af, flat):
    import build123d as bd

    text = (FIX / "build-fourbar.toml").read_text() + f'\n[drive]\nmotor = "{motor}"\n'
    text = text.replace("pin_diameter = 3.0", "pin_diameter = 3.0\nshaft_clearance = 0.08")
    lk = linkfab.loads(text, source="fourbar-" + motor)
    ps = P.make_parts(lk, own_layers(lk))
    crank = ps["crank"]
    c = 0.08
    r = (d + c) / 2
    f = flat + c / 2  # the flat's distance from the axis, grown by half the clearance
    O2, A = (lk.initial[lk.joint_index(j)] for j in ("O2", "A"))
    holes = concave_cylinders(crank.solid)
    # the pin hole at A is a full cylinder, the shaft hole at O2 a partial one (D)
    assert sorted(h[0] for h in holes) == pytest.approx(sorted([2 * r, lk.fabrication.hole_diameter]))
    bottom = crank.solid.faces().sort_by(bd.Axis.Z)[0]
    flats = [e for w in bottom.inner_wires() for e in w.edges() if e.geom_type == bd.GeomType.LINE]
    assert len(flats) == 1
    mid = flats[0].position_at(0.5)
    u = (A - O2) / np.linalg.norm(A - O2)
    # the flat faces the crank pin
    assert np.dot([mid.X - O2[0], mid.Y - O2[1]], u) == pytest.approx(f, abs=1e-9)
    assert flats[0].length == pytest.approx(2 * math.sqrt(r * r - f * f), abs=1e-9)
    seg = r * r * math.acos(f / r) - f * math.sqrt(r * r - f * f)
    L = np.linalg.norm(A - O2)
    R = lk.fabrication.bar_width / 2
    rp = lk.fabrication.hole_diameter / 2
    area = 2 * R * L + math.pi * R * R - math.pi * rp * rp - math.pi * r * r + seg
    assert crank.solid.volume == pytest.approx(area * lk.fabrication.thickness, rel=1e-9)
    assert ps["shaft-O2"].diameter == d and motor.upper()[:2] in ps["shaft-O2"].description.upper()


def test_frame_carries_pivots_and_mounting_holes(fourbar):
    lk, _, ps = fourbar
    frame = ps["ground"]
    w = lk.fabrication.bar_width
    holes = frame.profile.holes
    pivots = [h for h in holes if h.kind == "pin"]
    mounts = [h for h in holes if h.kind == "mount"]
    # the motor joint O2 is a round bearing hole in the frame (the D is in the crank)
    assert sorted(h.joint for h in pivots) == ["O2", "O4"]
    assert all(h.flat is None for h in holes)
    assert len(mounts) == 2  # the 50 mm ground is long enough for two
    joints = np.array([lk.initial[lk.joint_index(j)] for j in ("O2", "O4")])
    for m in mounts:
        assert np.min(np.linalg.norm(joints - m.center, axis=1)) >= w - 1e-9
        assert frame.profile.boundary_distance(m.center) >= m.radius
    assert len(concave_cylinders(frame.solid)) == 4


def test_pins_span_the_stack_and_spacers_fill_empty_layers(fourbar):
    lk, lay, ps = fourbar
    fab = lk.fabrication
    pitch = fab.thickness + fab.layer_gap
    for j in lk.pins:
        pin = ps[("shaft-" if j == "O2" else "pin-") + j]
        lo, hi = lay.pins[j]
        assert pin.layers == (lo, hi) and pin.joint == j and pin.component is None
        assert pin.length == pytest.approx((hi - lo) * pitch + fab.thickness)
        assert pin.solid.volume == pytest.approx(
            math.pi * (fab.pin_diameter / 2) ** 2 * pin.length, rel=1e-9
        )
        c = pin.solid.bounding_box().center()
        assert (c.X, c.Y) == pytest.approx(tuple(lk.initial[lk.joint_index(j)]))
        used = {lay.layer[c] for c in lk.components_of(j)}
        empty = [L for L in range(lo, hi + 1) if L not in used]
        sp = [p for p in ps.spacers if p.joint == j]
        assert sorted(p.layer for p in sp) == empty
        for s in sp:
            ring = math.pi * ((fab.bar_width / 2) ** 2 - (fab.hole_diameter / 2) ** 2)
            assert s.solid.volume == pytest.approx(ring * fab.thickness, rel=1e-9)
    # ground 0, rocker 3: the O4 pin crosses layers 1 and 2
    assert [p.name for p in ps.spacers] == ["spacer-O4-1", "spacer-O4-2"]


def test_pin_hardware_is_long_enough(fourbar):
    _, _, ps = fourbar
    for pin in ps.pins:
        if pin.kind == "shaft":
            assert "round shaft" in pin.description and pin.diameter == 3.0
            continue
        bolt = next(item for item, _ in pin.hardware if "bolt" in item)
        length = float(bolt.split("x")[1].split()[0])
        assert length >= pin.length + 2 * 0.5 + 4.0  # M3: washers DIN 125, locknut DIN 985
        assert dict(pin.hardware)["M3 washer DIN 125"] == 2


def test_overlapping_holes_are_refused():
    lk = linkfab.load(FIX / "build-close-holes.toml")
    with pytest.raises(DesignError, match=r"'coupler'.*'B'.*'Q'"):
        P.component_profiles(lk)  # (its motion is over-constrained: no layering exists)


def test_layering_must_cover_the_pin_components(fourbar):
    lk, lay, _ = fourbar
    bad = dataclasses.replace(lay, pins={**lay.pins, "O4": (0, 1)})
    with pytest.raises(DesignError, match="pin 'O4'"):
        P.make_parts(lk, bad)
    with pytest.raises(DesignError, match="component 'rocker'"):
        P.make_parts(lk, dataclasses.replace(
            lay, layer={"ground": 0, "crank": 1, "coupler": 2}, pins={}))


def test_names_are_unique_and_file_safe():
    text = (FIX / "build-fourbar.toml").read_text()
    text = text.replace("[components.coupler]", '[components."pin-A"]')
    text = text.replace("[components.rocker]", '[components."rock er/1"]')
    lk = linkfab.loads(text, "renamed")
    ps = P.make_parts(lk, own_layers(lk))
    names = [p.name for p in ps]
    assert len({n.lower() for n in names}) == len(names)
    assert all(n and all(ch.isalnum() or ch in "_.-" for ch in n) for n in names)
    assert ps.components[2].name == "pin-A" and ps.components[3].name == "rock_er_1"
    assert "pin-A-2" in names  # the pin at A yields to the component


def test_profile_outline_is_closed_and_tangent():
    rng = np.random.default_rng(3)
    for k in (1, 2, 3, 6, 12):
        pts = rng.normal(0, 20, (k, 2))
        prof = P.Profile.around(pts, 4.0)
        segs = prof.segments()
        ends = []
        for s in segs:
            if isinstance(s, P.Line):
                ends.append((np.array(s.start), np.array(s.end)))
            else:
                ends.append((s.point(0.0), s.point(1.0)))
        for (a0, a1), (b0, b1) in zip(ends, ends[1:] + ends[:1]):
            assert np.allclose(a1, b0, atol=1e-9)
        arcs = [s for s in segs if isinstance(s, P.Arc)]
        assert sum(a.sweep for a in arcs) == pytest.approx(2 * math.pi)  # convex, tangent
        assert prof.area == pytest.approx(rounded_hull_area(pts, 4.0), rel=1e-6)


def test_profile_offset_is_kerf_compensation():
    h = P.Hole((0.0, 0.0), 3.2, "shaft", "O", flat=1.2, flat_angle=0.3)
    prof = P.Profile.around(np.array([[0.0, 0.0], [30.0, 0.0]]), 4.0, [h])
    cut = prof.offset(0.1)
    assert cut.radius == pytest.approx(4.1)
    assert cut.holes[0].diameter == pytest.approx(3.0)
    assert cut.holes[0].flat == pytest.approx(1.1)
    with pytest.raises(DesignError, match="joint 'O'"):
        prof.offset(1.5)


def test_an_input_that_only_rocks_gets_a_servo_and_a_continuous_motor_is_refused(tmp_path):
    """The Peaucellier inversor's profile rocks ±45° inside its reach of ±72.17°: the
    build names a servo with a horn; the N20 gearmotor on it is a failed check (exit 1)
    with the range named, and nothing is written."""
    from linkfab.cli.main import main

    path = ROOT / "designs" / "peaucellier-lipkin.toml"
    ver = linkfab.verify(linkfab.load(path), linkfab.BuildOptions(no_check=True))
    assert ver.drive.kind == "servo" and not ver.drive.reach.full_turn
    assert math.degrees(ver.drive.reach.high) == pytest.approx(72.17, abs=0.01)
    (shaft,) = [p for p in ver.parts.pins if p.kind == "shaft"]
    assert "servo" in shaft.description and "horn" in shaft.hardware[0][0]
    jansen = linkfab.verify(linkfab.load(ROOT / "designs" / "jansen-leg.toml"),
                            linkfab.BuildOptions(no_check=True))
    assert jansen.drive.kind == "continuous"
    bad = tmp_path / "p.toml"
    bad.write_text(path.read_text(encoding="utf-8") + '\n[drive]\nmotor = "n20"\n')
    with pytest.raises(linkfab.DriveError, match=r"oscillating input, range -72.17\.\.72.17°"):
        linkfab.verify(linkfab.load(bad), linkfab.BuildOptions(no_check=True))
    assert main(["build", str(bad), "-o", str(tmp_path / "out")]) == 1
    assert not (tmp_path / "out").exists()


def _outline_distance(q: np.ndarray, corners: np.ndarray, r: float) -> np.ndarray:
    """Distance from point q to the hull of `corners` (n, K, 2) grown by r at each of n
    poses (scipy's hull per pose, edges by projection): negative inside."""
    out = np.empty(len(corners))
    for i, c in enumerate(corners):
        h = c[ConvexHull(c).vertices] if len(c) > 2 else c
        a, b = h, np.roll(h, -1, axis=0)
        ab, aq = b - a, q - a
        t = np.clip(np.sum(aq * ab, 1) / np.maximum(np.sum(ab * ab, 1), 1e-300), 0, 1)
        d = np.linalg.norm(aq - t[:, None] * ab, axis=1).min()
        side = ab[:, 0] * aq[:, 1] - ab[:, 1] * aq[:, 0]
        inside = len(h) > 2 and (np.all(side >= 0) or np.all(side <= 0))
        out[i] = (-d if inside else d) - r
    return out


@pytest.mark.parametrize("design,below", [("crank-rocker-plate", True), ("jansen-leg", False)])
def test_mounting_holes_keep_clear_of_the_parts_under_their_frame(design, below):
    """A frame screwed to the base has its mounting holes where no moving part under it
    passes within 1 mm of the screw's standoff tube (bar_width) at any sample: the
    crank-rocker's frame is on layer 3 over its coupler, which sweeps the middle of the
    frame's edge; the Jansen leg's frame is at the bottom and keeps its places."""
    lk = linkfab.load(ROOT / "designs" / f"{design}.toml")
    m = linkfab.simulate(lk)
    lay = linkfab.assign_layers(lk, m)
    fab = lk.fabrication
    frame = next(c for c, comp in lk.components.items() if comp.fixed)
    holes = [h for h in P.component_profiles(lk, lay)[frame].holes if h.kind == "mount"]
    plain = [h for h in P.component_profiles(lk)[frame].holes if h.kind == "mount"]
    under = [c for c in lk.components if lay.layer[c] < lay.layer[frame]]
    assert bool(under) == below
    assert holes
    for h in holes:
        for c in under:
            idx = [lk.joint_index(j) for j in lk.components[c].joints]
            d = _outline_distance(np.array(h.center), m.positions[:, idx], fab.bar_width / 2)
            assert d.min() >= fab.bar_width / 2 + P.MOUNT_MARGIN - 1e-9, (c, h.center)
    if below:  # the edge's middle is swept: that hole moved
        swept = [h.center for h in plain if h.center not in [k.center for k in holes]]
        assert swept
    else:
        assert [h.center for h in holes] == [h.center for h in plain]


def test_mounting_tubes_are_in_the_3d_check():
    """The crank-rocker's frame, on layer 3, stands on two standoff tubes (its mounting
    screws) from the base: they are solids of the 3D check, fixed with the frame, and
    every moving part keeps at least MOUNT_MARGIN from them over the cycle; a frame on
    the lowest layer (the Jansen leg's) has none."""
    lk = linkfab.load(ROOT / "designs" / "crank-rocker-plate.toml")
    v = linkfab.verify(lk)
    ps, rep = v.parts, v.interference
    tubes = ps.mount_screws()
    frame = ps["ground"]
    assert [t.name for t in tubes] == ["mount-ground-1", "mount-ground-2"]
    centres = sorted(h.center for h in frame.profile.holes if h.kind == "mount")
    for t in tubes:
        assert t.z == (0.0, frame.z[0]) and t.diameter == lk.fabrication.bar_width
        assert t.name in rep.parts
        assert {frozenset(("ground", t.name))} <= {frozenset(p) for p in rep.attached}
        for pr in rep.pairs:
            if t.name in (pr.a, pr.b) and pr.b != "ground" and pr.a != "ground":
                assert pr.bound >= P.MOUNT_MARGIN - 0.01, pr  # (the tessellation: 0.005)
    bb = [t.solid.bounding_box() for t in tubes]
    assert sorted((round(b.center().X, 9), round(b.center().Y, 9)) for b in bb) == [
        (round(x, 9), round(y, 9)) for x, y in centres]
    assert rep.ok
    for t in tubes:  # what to buy: the screw through the frame 10 mm into the base, a tube
        (screw, n), (tube, m) = t.hardware
        L = int(screw.split("x")[1].split()[0])
        assert n == m == 1 and screw.startswith("M3x") and "countersunk" in screw
        assert frame.z[1] + P.MOUNT_DEPTH <= L < frame.z[1] + P.MOUNT_DEPTH + 6
        assert tube == f"standoff tube Ø8/Ø3.2 x {frame.z[0]:.1f} mm"
    jansen = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    lay = linkfab.assign_layers(jansen)
    assert not P.make_parts(jansen, lay).mount_screws()
