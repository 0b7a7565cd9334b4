"""Tests of the 3D interference check (linkfab/interference.py, linkfab/cli_check.py).

Independent references: 2D segment distances computed here, B-rep volumes from
build123d booleans, closed-form circle areas, and brute-force manifold3d tests of every
pair at every pose (no broad phase, no bounds).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import linkfab
from linkfab.checks import interference as itf
from linkfab.cli.main import main
from linkfab.errors import InterferenceError, LinkfabError
from linkfab.fabrication.parts import make_parts
from linkfab.kinematics.motion import simulate
from linkfab.layering.assign import pinned_layering
from linkfab.model.design import load

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = sorted((ROOT / "designs").glob("*.toml"))
FIX = ROOT / "tests" / "fixtures"
CROSSING = FIX / "check-crossing-bars.toml"
ZERO = FIX / "check-zero-clearance.toml"
NEGATIVE = FIX / "check-negative-clearance.toml"


def _build(path):
    """The pipeline up to the parts (`linkfab.verify`, the one every caller uses)."""
    return linkfab.verify(load(path), linkfab.BuildOptions(no_check=True))


@pytest.fixture(scope="module")
def jansen():
    return _build(ROOT / "designs" / "jansen-leg.toml")


@pytest.fixture(scope="module")
def jansen_report(jansen):
    return itf.check_interference(jansen)


@pytest.fixture(scope="module")
def crossing_report():
    return itf.check_interference(CROSSING)


# -- independent helpers -----------------------------------------------------------------------


def _seg_dist(p0, p1, q0, q1):
    """Distance between 2D segments: each segment densely sampled against the exact
    point-segment distance to the other (independent of linkfab)."""

    def point_seg(p, a, b):  # p (N, 2)
        ab = b - a
        t = np.clip((p - a) @ ab / (ab @ ab), 0, 1)
        return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)

    ts = np.linspace(0, 1, 2001)[:, None]
    return min(point_seg(p0 + ts * (p1 - p0), q0, q1).min(),
               point_seg(q0 + ts * (q1 - q0), p0, p1).min())


def _dist_to_convex(q, poly):
    """Exact distance from point q to the convex polygon poly (K, 2), any order, with
    repeated vertices allowed: 0 inside, else the nearest edge."""
    P = np.unique(np.round(poly, 12), axis=0)
    if len(P) == 1:
        return float(np.linalg.norm(q - P[0]))
    c = P.mean(axis=0)
    P = P[np.argsort(np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]))]
    best, inside = math.inf, len(P) >= 3
    for k in range(len(P)):
        a, b = P[k], P[(k + 1) % len(P)]
        ab = b - a
        t = np.clip(np.dot(q - a, ab) / np.dot(ab, ab), 0, 1)
        best = min(best, float(np.linalg.norm(q - (a + t * ab))))
        inside &= ab[0] * (q[1] - a[1]) - ab[1] * (q[0] - a[0]) >= 0
    return 0.0 if inside else best


def _pose(lk, positions, comp):
    """Rotation angle (rad) and translation taking component `comp` from x̄ to positions."""
    a, b = (lk.joint_index(j) for j in lk.components[comp].joints[:2])
    xa, xb = lk.initial[a], lk.initial[b]
    ya, yb = positions[a], positions[b]
    th = math.atan2(*(yb - ya)[::-1]) - math.atan2(*(xb - xa)[::-1])
    c, s = math.cos(th), math.sin(th)
    t = ya - np.array([c * xa[0] - s * xa[1], s * xa[0] + c * xa[1]])
    return th, t


def _brep_placed(solid, th, t):
    from build123d import Location

    return solid.moved(Location((float(t[0]), float(t[1]), 0.0), (0, 0, math.degrees(th))))


def _brute(build, samples):
    """Every pair × pose by manifold3d directly: {pair: (gaps, volumes)}, the pins'
    hardware included."""
    lk, parts = build.linkage, list(build.parts) + list(build.parts.fasteners())
    meshes = [itf.mesh_part(p) for p in parts]
    out = {}
    T = {}
    for k, i in enumerate(samples):
        pos = build.motion.positions[i]
        for p in parts:
            if p.component is not None:
                th, t = _pose(lk, pos, p.component)
            elif p.joint is not None:
                th, t = 0.0, pos[lk.joint_index(p.joint)] - lk.initial[lk.joint_index(p.joint)]
            else:
                th, t = 0.0, np.zeros(2)
            c, s = math.cos(th), math.sin(th)
            T[k, p.name] = np.array([[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, 0]])
    for a in range(len(parts)):
        for b in range(a + 1, len(parts)):
            gaps, vols = [], []
            for k in range(len(samples)):
                A = meshes[a].manifold.transform(T[k, parts[a].name])
                B = meshes[b].manifold.transform(T[k, parts[b].name])
                v = (A ^ B).volume()
                vols.append(v)
                gaps.append(0.0 if v > itf.VOLUME_TOL else A.min_gap(B, 4 * itf.SEARCH))
            out[parts[a].name, parts[b].name] = (np.array(gaps), np.array(vols))
    return out


# -- every bundled design -----------------------------------------------------------------------


@pytest.mark.xdist_group("bundled-layering")  # one worker computes the layerings once
@pytest.mark.parametrize("path", DESIGNS, ids=[p.stem for p in DESIGNS])
def test_bundled_design_passes(path, bundled_layering):
    lk, motion, lay = bundled_layering(path)  # every bundled design must layer and pass
    rep = itf.check_interference(lk, motion=motion, layering=lay)
    assert rep.ok, rep.summary()
    assert len(rep.samples) == lk.motion.samples
    fab = lk.fabrication
    radial = (fab.hole_diameter - fab.pin_diameter) / 2
    holes = {(p.a, p.b): p for p in rep.pairs if p.relation == "hole"}
    attached = {frozenset(p) for p in rep.attached}
    # every pin is tested in every hole it passes through (a motor shaft and its crank
    # are fastened, not tested; so are a printed pin and the part it is fused to)
    for j in lk.pins:
        motor = any(m.joint == j for m in lk.motors)
        pin = f"{'shaft' if motor else 'pin'}-{j}"
        for c in lk.components_of(j):
            if any(m.joint == j and m.drives == c for m in lk.motors):
                continue
            if frozenset((c, pin)) in attached:
                continue
            assert (c, pin) in holes, (c, pin)
    for (a, b), p in holes.items():
        if any(n.startswith(("pin-", "shaft-")) for n in (a, b)):
            # a pin in a hole shows the radial clearance, up to the tessellation (0.005 mm)
            assert p.exact and radial - 0.006 <= p.clearance <= radial + 1e-6, p
            assert 0 < p.bound <= p.clearance + 1e-12
        else:  # two spacers of one joint cannot share a layer
            raise AssertionError(p)


def test_jansen_pins_show_clearance_and_speed(jansen, jansen_report):
    rep = jansen_report
    assert rep.ok
    fab = jansen.linkage.fabrication
    radial = (fab.hole_diameter - fab.pin_diameter) / 2  # 0.1 mm
    # tessellation: holes are polygons inscribed in the true circle
    r_hole = fab.hole_diameter / 2
    sag = r_hole * (1 - math.cos(itf.ANGULAR_TOLERANCE / 2))
    holes = {(p.a, p.b): p for p in rep.pairs if p.relation == "hole"}
    lk = jansen.linkage
    for j in lk.pins:
        pin = f"shaft-{j}" if any(m.joint == j for m in lk.motors) else f"pin-{j}"
        for c in lk.components_of(j):
            if any(m.joint == j and m.drives == c for m in lk.motors):
                assert (c, pin) in rep.attached  # the D-shaft turns with its crank
                continue
            p = holes[(c, pin)]
            assert radial - sag - 1e-3 <= p.clearance <= radial + 1e-9, p
            assert p.bound <= p.clearance and p.bound > radial - 2 * sag - 1e-3
            assert p.collisions == 0
    assert len(rep.samples) == 360
    assert rep.pair_poses == len(rep.pairs) * 360


def test_matches_brute_force_on_a_passing_design():
    build = _build(ROOT / "designs" / "crank-rocker-plate.toml")
    samples = list(range(0, 360, 30))
    rep = itf.check_interference(build, poses=samples)
    brute = _brute(build, samples)
    twin = itf.check_interference(build, poses=samples, jobs=2)
    assert [p.to_dict() for p in twin.pairs] == [p.to_dict() for p in rep.pairs]
    tested = {(p.a, p.b): p for p in rep.pairs}
    for key, (gaps, vols) in brute.items():
        if key not in tested:
            assert key in rep.attached or key[::-1] in rep.attached
            continue
        p = tested[key]
        true = float(gaps.min())  # capped at 4 * SEARCH by the brute-force min_gap
        assert p.bound <= true + 1e-9 or true >= 4 * itf.SEARCH - 1e-9, (key, p.bound, true)
        if true < itf.SEARCH:
            assert p.exact and true - 1e-9 <= p.clearance <= true + itf.RESOLUTION, (key, p, true)
            assert samples.index(p.sample) in np.flatnonzero(gaps <= p.clearance + 1e-9)
        else:
            assert not p.exact or p.clearance >= itf.SEARCH
        assert np.all(vols <= itf.VOLUME_TOL)
    assert rep.ok


# -- designs that collide ---------------------------------------------------------------------------


def test_crossing_bars_on_one_layer(crossing_report):
    rep = crossing_report
    lk = load(CROSSING)
    motion = simulate(lk)
    w = lk.fabrication.bar_width
    P = motion.positions
    j = lk.joint_index
    d = np.array([_seg_dist(P[i, j("O2")], P[i, j("A")], P[i, j("O4")], P[i, j("B")])
                  for i in range(len(P))])
    must = set(np.flatnonzero(d < w - 0.05).tolist())  # 2D footprints overlap
    never = set(np.flatnonzero(d > w + 0.05).tolist())
    assert must and never
    hit = {c.sample for c in rep.collisions if {c.a, c.b} == {"crank", "rocker"}}
    assert must <= hit and not (hit & never)
    assert not rep.ok
    first = rep.first
    assert {first.a, first.b} == {"crank", "rocker"} and first.sample == min(hit)
    assert first.sample in must or d[first.sample] < w + 0.05
    assert rep.pair("crank", "rocker").collisions == len(hit)
    assert "pinned" in rep.note
    # the overlap volume agrees with the B-rep intersection of the same solids
    worst = max((c for c in rep.collisions if {c.a, c.b} == {"crank", "rocker"}),
                key=lambda c: c.volume)
    parts = _parts_of(lk)
    pos = motion.positions[worst.sample]
    crank = _brep_placed(parts["crank"].solid, *_pose(lk, pos, "crank"))
    rocker = _brep_placed(parts["rocker"].solid, *_pose(lk, pos, "rocker"))
    brep = (crank & rocker).volume
    assert worst.volume == pytest.approx(brep, rel=0.01)


def _parts_of(lk):
    return make_parts(lk, pinned_layering(lk, simulate(lk)))


def test_crossing_matches_brute_force():
    lk = load(CROSSING)
    motion = simulate(lk)
    lay = pinned_layering(lk, motion)
    build = SimpleNamespace(linkage=lk, motion=motion, layering=lay, parts=make_parts(lk, lay))
    samples = list(range(36, 60, 2))
    rep = itf.check_interference(build, poses=samples)
    brute = _brute(build, samples)
    want = {(a, b, samples[k]) for (a, b), (g, v) in brute.items()
            for k in np.flatnonzero((v > itf.VOLUME_TOL) | (g < itf.CONTACT))
            if (a, b) not in rep.attached}
    got = {(c.a, c.b, c.sample) for c in rep.collisions}
    assert got == want and got
    for c in rep.collisions:
        assert c.volume == pytest.approx(brute[c.a, c.b][1][samples.index(c.sample)], abs=1e-9)


def test_zero_clearance_is_reported_at_the_pins():
    lk = load(ZERO)
    rep = itf.check_interference(lk)
    assert not rep.ok
    pairs = {(c.a, c.b) for c in rep.collisions}
    assert pairs and all(rep.pair(a, b).relation == "hole" for a, b in pairs)
    holes = [p for p in rep.pairs if p.relation == "hole"]
    assert {(p.a, p.b) for p in holes} == pairs  # every pin in every hole, nothing else
    for p in holes:
        assert p.collisions == len(rep.samples) and p.clearance == 0.0
    # touching, not a real overlap: any volume is tessellation sliver
    assert max(c.volume for c in rep.collisions) < 0.05


def test_negative_clearance_overlap_matches_the_annulus():
    lk = load(NEGATIVE)
    rep = itf.check_interference(lk)
    fab = lk.fabrication
    rp, rh = fab.pin_diameter / 2, fab.hole_diameter / 2
    annulus = math.pi * (rp * rp - rh * rh) * fab.thickness  # 1.390 mm³
    assert not rep.ok
    for c in rep.collisions:
        assert rep.pair(c.a, c.b).relation == "hole" and c.kind == "overlap"
        assert c.volume == pytest.approx(annulus, rel=0.02)
    assert len(rep.collisions) == len(rep.samples) * len(
        [p for p in rep.pairs if p.relation == "hole"])


def test_part_moved_by_hand_into_another():
    from build123d import Box, Location, Pos

    build = _build(ROOT / "designs" / "crank-rocker-plate.toml")
    lk = build.linkage
    crank = build.parts["crank"]
    # a 6 x 2 mm block on the crank's centre line, 1 mm deep into its top face, ending
    # inside the layer gap above: 12 mm³ of overlap at sample 0 (x̄)
    a, b = (lk.initial[lk.joint_index(j)] for j in lk.components["crank"].joints)
    mid, ang = (a + b) / 2, math.degrees(math.atan2(*(b - a)[::-1]))
    z1 = crank.z[1]
    gap = lk.fabrication.layer_gap
    block = Box(6, 2, 1 + gap / 2).moved(Location((mid[0], mid[1], z1 - 1 + (1 + gap / 2) / 2),
                                                   (0, 0, ang)))
    extra = SimpleNamespace(name="block", kind="frame", component=None, joint=None, solid=block)
    samples = list(range(0, 360, 3))
    rep = itf.check_interference(build, poses=samples, parts=list(build.parts) + [extra])
    hits = {c.sample: c for c in rep.collisions}
    assert {c.b for c in rep.collisions} == {"block"}
    assert hits[0].a == "crank" and hits[0].volume == pytest.approx(12.0, abs=1e-6)
    # every sample against the B-rep volume of the block and the placed crank
    for i in samples[:6] + samples[-6:]:
        placed = _brep_placed(crank.solid, *_pose(lk, build.motion.positions[i], "crank"))
        inter = placed & block
        brep = inter.volume if inter is not None else 0.0
        if brep > 1e-6:
            assert hits[i].volume == pytest.approx(brep, rel=1e-3, abs=1e-4)
        else:
            assert i not in hits
    # a pin pushed 0.3 mm sideways into both its holes
    d = 0.3
    pin = build.parts["pin-A"]
    moved = dataclasses.replace(pin, solid=Pos(d, 0, 0) * pin.solid)
    parts = [moved if p.name == "pin-A" else p for p in build.parts]
    rep = itf.check_interference(build, poses=[0, 90, 180, 270], parts=parts)
    fab = lk.fabrication
    rp, rh = fab.pin_diameter / 2, fab.hole_diameter / 2
    lens = (rp * rp * math.acos((d * d + rp * rp - rh * rh) / (2 * d * rp))
            + rh * rh * math.acos((d * d + rh * rh - rp * rp) / (2 * d * rh))
            - 0.5 * math.sqrt((-d + rp + rh) * (d + rp - rh) * (d - rp + rh) * (d + rp + rh)))
    outside = (math.pi * rp * rp - lens) * fab.thickness
    cols = [c for c in rep.collisions if "pin-A" in (c.a, c.b)]
    assert {tuple(sorted((c.a, c.b))) for c in cols} == {("crank", "pin-A"), ("coupler", "pin-A")}
    assert len(cols) == 8 and len(rep.collisions) == 8
    for c in cols:
        assert c.volume == pytest.approx(outside, rel=0.03)


# -- pieces ------------------------------------------------------------------------------------------


def test_revolution_envelope_contains_the_turned_part(jansen):
    lk = jansen.linkage
    bar = itf.mesh_part(jansen.parts["c"])
    q = lk.initial[lk.joint_index("B")]
    env = itf.revolution_envelope(bar, q)
    reach = np.max(np.linalg.norm(bar.vertices[:, :2] - q, axis=1))
    z0, z1 = bar.vertices[:, 2].min(), bar.vertices[:, 2].max()
    assert env.volume() == pytest.approx(math.pi * reach**2 * (z1 - z0), rel=1e-3)
    for deg in (0, 17, 90, 133.3, 250):
        th = math.radians(deg)
        c, s = math.cos(th), math.sin(th)
        R = np.array([[c, -s], [s, c]])
        t = q - R @ q
        M = np.array([[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, 0]])
        turned = bar.manifold.transform(M)
        assert (turned - env).volume() < 1e-6
    pin = itf.mesh_part(jansen.parts["pin-A"])
    qa = lk.initial[lk.joint_index("A")]
    envp = itf.revolution_envelope(pin, qa)
    r = lk.fabrication.pin_diameter / 2
    h = np.ptp(pin.vertices[:, 2])
    assert envp.volume() == pytest.approx(math.pi * r * r * h, rel=2e-3)


def test_bounding_core_contains_every_point():
    rng = np.random.default_rng(1)
    from build123d import Circle, Pos, SlotCenterToCenter, extrude

    # a stadium of width 8 and length 40: a segment core of radius 4
    slot = extrude(Pos(3, -2) * SlotCenterToCenter(40, 8), 3)
    m = itf.mesh_part(SimpleNamespace(name="s", kind="bar", component=None, joint=None,
                                      solid=slot))
    core, r = itf.bounding_core(m.hull[:, :2])
    assert r == pytest.approx(4.0, abs=1e-3)
    assert np.linalg.norm(core[1] - core[0]) == pytest.approx(40.0, abs=1e-2)
    disc = extrude(Pos(5, 5) * Circle(3), 2)
    m = itf.mesh_part(SimpleNamespace(name="d", kind="pin", component=None, joint=None,
                                      solid=disc))
    core, r = itf.bounding_core(m.hull[:, :2])
    assert np.allclose(core, [5, 5], atol=1e-3) and r == pytest.approx(3.0, abs=1e-3)
    for _ in range(20):
        pts = rng.normal(size=(30, 2)) * rng.uniform(0.1, 10, size=2)
        core, r = itf.bounding_core(pts)
        assert all(_dist_to_convex(q, core) <= r + 1e-9 for q in pts)


def test_displacement_bounds_every_vertex(jansen):
    mesh = itf.mesh_part(jansen.parts["foot"])
    rng = np.random.default_rng(7)
    th = rng.uniform(-np.pi, np.pi, 50)
    rot = np.exp(1j * th)
    shift = rng.normal(size=50) * 20 + 1j * rng.normal(size=50) * 20
    for i in (0, 13, 49):
        bound = itf.displacement_bound(rot, shift, mesh, i)
        V = mesh.vertices[:, 0] + 1j * mesh.vertices[:, 1]
        true = np.abs((rot[:, None] - rot[i]) * V[None] + (shift - shift[i])[:, None]).max(1)
        assert np.all(true <= bound + 1e-9)


def test_part_transforms_follow_the_joints(jansen):
    lk, parts = jansen.linkage, list(jansen.parts)
    pos = jansen.motion.positions[::40]
    T = itf.part_transforms(lk, parts, pos)
    for k, p in enumerate(parts):
        joints = lk.components[p.component].joints if p.component else [p.joint]
        for jn in joints:
            j = lk.joint_index(jn)
            x = T[:, k, :, :3] @ np.array([*lk.initial[j], 1.0]) + T[:, k, :, 3]
            assert np.allclose(x[:, :2], pos[:, j], atol=1e-9)
            assert np.allclose(x[:, 2], 1.0)
        if p.component is None:
            assert np.allclose(T[:, k, :, :3], np.eye(3))


def test_pose_samples():
    assert np.array_equal(itf.pose_samples(360), np.arange(360))
    s = itf.pose_samples(360, 12, extra=[7])
    assert np.array_equal(s, sorted(set(range(0, 360, 30)) | {7}))
    assert np.array_equal(itf.pose_samples(10, 50), np.arange(10))
    assert np.array_equal(itf.pose_samples(10, [3, 1, 3]), [1, 3])
    for bad in ([10], [-1], [], [1.5]):
        with pytest.raises(LinkfabError):
            itf.pose_samples(10, bad)
    with pytest.raises(LinkfabError):
        itf.pose_samples(10, 0)


def test_mesh_inputs_and_repair(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(2, 3, 4))
    m = itf.mesh_part(SimpleNamespace(name="b", kind="frame", component=None, joint=None,
                                      solid=box))
    assert m.volume == pytest.approx(24.0) and not m.repaired
    path = tmp_path / "b.stl"
    box.export(path)
    assert itf.mesh_part(SimpleNamespace(name="f", kind="x", component=None, joint=None,
                                         solid=str(path))).volume == pytest.approx(24.0)
    # a box with one face deleted: trimesh closes the hole
    holed = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    r = itf.mesh_part(SimpleNamespace(name="h", kind="x", component=None, joint=None,
                                      solid=holed))
    assert r.repaired and r.volume == pytest.approx(24.0)
    junk = trimesh.Trimesh(np.random.default_rng(0).normal(size=(30, 3)),
                           np.arange(30).reshape(10, 3), process=False)
    with pytest.raises(InterferenceError, match="'j'"):
        itf.mesh_part(SimpleNamespace(name="j", kind="x", component=None, joint=None,
                                      solid=junk))


def test_report_dict_and_summary(crossing_report, jansen_report):
    d = json.loads(json.dumps(crossing_report.to_dict()))
    assert d["ok"] is False and d["collisions"][0]["sample"] == crossing_report.first.sample
    assert d["pair_poses"] == len(d["pairs"]) * d["poses"]
    assert {"a", "b", "sample", "volume", "kind"} <= set(d["collisions"][0])
    assert {"clearance", "sample", "bound", "exact", "relation"} <= set(d["pairs"][0])
    assert "COLLISION: 'crank' and 'rocker' at sample" in crossing_report.summary()
    j = jansen_report.to_dict()
    assert j["ok"] and j["collisions"] == [] and j["min_clearance"]["relation"] == "hole"
    assert ["crank", "shaft-O"] in j["attached"]
    lk = load(ROOT / "designs" / "jansen-leg.toml")
    for a, b in j["attached"]:  # else a pin's hardware with the parts at its joint
        if [a, b] != ["crank", "shaft-O"]:
            hw, other = (a, b) if a.startswith(("head-", "nut-")) else (b, a)
            joint = hw.split("-", 1)[1]
            assert hw.startswith(("head-", "nut-"))
            assert other in lk.components_of(joint) or other.split("-")[1] == joint


def test_bad_input():
    with pytest.raises(LinkfabError, match="expected a Linkage, a design file or a pipeline result"):
        itf.check_interference(42)


# -- the command ---------------------------------------------------------------------------------------


def test_cli_check(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["check", str(ROOT / "designs" / "crank-rocker-plate.toml"), "--poses", "24",
                 "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["ok"] and 24 <= rep["poses"] <= 25
    assert "no collisions" in capsys.readouterr().out
    assert main(["check", str(CROSSING)]) == 1
    err = capsys.readouterr().err
    assert "parts collide: 'crank' and 'rocker' at sample" in err
    assert main(["check", str(tmp_path / "missing.toml")]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 1\nname = 'x'\n[joints\n")
    assert main(["check", str(bad)]) == 2


def test_cli_check_layering_refusal(capsys):
    assert main(["check", str(ROOT / "tests" / "fixtures" / "layers-two-legs-one-crank.toml")]) == 1
    assert "no collision-free stack" in capsys.readouterr().err


# the 4-layer stack a layering finds when it ignores the bolts' heads and nuts (the bare
# pins only, as if the hardware took no room)
_NO_HARDWARE_STACK = {"ground": 0, "crank": 1, "j": 2, "k": 3, "upper": 1, "c": 2, "f": 2,
                      "foot": 1}


def test_hardware_is_in_the_check():
    # pinned to that stack, the Jansen leg has no layering; the 3D check of the pinned
    # stack, which has the hardware, finds where it hits the parts around it
    text = (ROOT / "designs" / "jansen-leg.toml").read_text()
    for c, k in _NO_HARDWARE_STACK.items():
        head = f"[components.{c}]\n"
        text = text.replace(head, head + f"layer = {k}\n")
    lk = linkfab.loads(text)
    rep = itf.check_interference(lk, poses=72)
    assert "checked the pinned stack" in rep.note
    assert {f"{k}-{j}" for j in "ABCDEF" for k in ("head", "nut")} <= set(rep.parts)
    assert not rep.ok
    hw = {c.a for c in rep.collisions} | {c.b for c in rep.collisions}
    assert all(c.a.startswith(("head-", "nut-")) or c.b.startswith(("head-", "nut-"))
               for c in rep.collisions)
    assert {"nut-A", "ground"} <= hw  # the crank pin's nut sweeps over the frame
    # with the hardware in the layering, the same check passes
    res = itf.check_interference(load(ROOT / "designs" / "jansen-leg.toml"), poses=72)
    assert res.ok and res.note == ""
