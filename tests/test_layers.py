"""Tests of linkfab.layers: every assignment is confirmed by an independent brute-force
checker (all pairs, all samples, plus poses between samples), small designs reach the
brute-force minimum, and refusals name their culprits."""

import itertools
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.errors import DesignError, LayeringError
from linkfab.layering import assign as layers
from linkfab.layering import solve as layers_solve

ROOT = Path(__file__).resolve().parents[1]
FIX = Path(__file__).resolve().parent / "fixtures"
DESIGNS = sorted((ROOT / "designs").glob("*.toml"))


# -- an independent checker -------------------------------------------------------------
#
# The clearance between two rounded footprints is computed here through the Minkowski
# difference of their cores (conv{a - b}): its distance to the origin is 0 if some
# triangle of difference points contains the origin, else the least distance from the
# origin to a segment between two difference points. No code of linkfab.geometry is used.


def _origin_segment_distance(a, b):
    ab = b - a
    den = np.sum(ab * ab, axis=-1)
    t = np.clip(np.where(den > 0, -np.sum(a * ab, axis=-1) / np.where(den > 0, den, 1), 0), 0, 1)
    p = a + t[..., None] * ab
    return np.sqrt(np.sum(p * p, axis=-1))


def core_distance(X, ia, ib):
    """Distance between conv(X[:, ia]) and conv(X[:, ib]) per pose, shape (n,)."""
    D = (X[:, ia, None, :] - X[:, None, ib, :]).reshape(len(X), -1, 2)
    m = D.shape[1]
    best = np.min(np.linalg.norm(D, axis=-1), axis=1)
    for i, j in itertools.combinations(range(m), 2):
        best = np.minimum(best, _origin_segment_distance(D[:, i], D[:, j]))
    inside = np.zeros(len(X), bool)
    for i, j, k in itertools.combinations(range(m), 3):
        a, b, c = D[:, i], D[:, j], D[:, k]
        area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        s1 = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        s2 = b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0]
        s3 = c[:, 0] * a[:, 1] - c[:, 1] * a[:, 0]
        same = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
        inside |= same & (np.abs(area) > 1e-12)
    return np.where(inside, 0.0, best)


def check_angles(lk, phi):
    """The samples plus the poses at 1/4, 1/2 and 3/4 of every step (also the step
    from the last sample back to the first when the profile closes)."""
    phi = np.asarray(phi, float)
    steps = list(zip(phi[:-1], phi[1:]))
    wrap = (phi[0] - phi[-1] + np.pi) % (2 * np.pi) - np.pi
    if len(phi) > 1 and abs(wrap) <= 1.5 * np.abs(np.diff(phi)).max():
        steps.append((phi[-1], phi[-1] + wrap))
    extra = [a + t * (b - a) for a, b in steps for t in (0.25, 0.5, 0.75)]
    return np.concatenate([phi, np.array(extra)])


# Bought hardware at a pin, from the standards (mm): ISO 7380 button head (M3: dk 5.7,
# k 1.65; M4: 7.6, 2.2); DIN 125 washer (7.0 x 0.5; 9.0 x 0.8); DIN 985 locknut (m 4.0,
# e 6.01; 5.0, 7.66); the bolt ends one thread pitch (1 mm) past the nut. Head and washer
# above the pin's top layer, washer, nut and bolt end below its bottom layer; a motor
# shaft has none. The widest part is the washer.
HARDWARE = {
    3.0: {"radius": 7.0 / 2, "above": 0.5 + 1.65, "below": 0.5 + 4.0 + 1.0},
    4.0: {"radius": 9.0 / 2, "above": 0.8 + 2.2, "below": 0.8 + 5.0 + 1.0},
}


def _kit(fab):
    """The hardware of every pin of a bundled design: the M3/M4 locknut kit, or a printed
    pin's cap (a layer gap above its stack, nothing below)."""
    if fab.fastener == "printed":
        return {"radius": (fab.pin_diameter + 3.0) / 2, "above": fab.layer_gap + 1.2,
                "below": 0.0}
    return HARDWARE[fab.pin_diameter]


def hardware_layers(fab):
    """(below, above): layers next to a stack that the hardware reaches into, from z."""
    pitch = fab.thickness + fab.layer_gap
    hw = _kit(fab)
    out = []
    for reach in (hw["below"], hw["above"]):
        k = 0
        while (k + 1) * pitch - fab.thickness < reach:  # layer k+1 away starts below reach
            k += 1
        out.append(k)
    return tuple(out)


class Brute:
    """All clearances of a design over the check poses, by the independent method."""

    def __init__(self, lk, phi):
        self.lk = lk
        self.phi = check_angles(lk, phi)
        self.X = linkfab.simulate(lk, angles=self.phi).positions
        self.comps = list(lk.components)
        self.idx = {c: [lk.joint_index(j) for j in lk.components[c].joints] for c in self.comps}
        self.R = lk.fabrication.bar_width / 2
        self.rp = (lk.fabrication.pin_diameter + lk.fabrication.clearance) / 2
        self.hw = _kit(lk.fabrication)
        self.shafts = {m.joint for m in lk.motors}
        # the keep-out disc of a pin: its spacer rings (bar_width/2) and its hardware
        self.rh = max(self.R, self.hw["radius"] + lk.fabrication.clearance / 2)
        self.rs = max(self.R, self.rp)
        self.reach = hardware_layers(lk.fabrication)

    def at(self, angle):
        """The same checker at the single pose `angle`."""
        one = Brute.__new__(Brute)
        one.__dict__.update(self.__dict__)
        one.phi = np.array([angle])
        one.X = linkfab.simulate(self.lk, angles=one.phi).positions
        return one

    def clearance(self, c):
        """Clearance per pose for a Conflict (component pair, pin conflict, pin pair)."""
        if c.pin and c.b in self.lk.pins:
            return self.pins(c.a, c.b)
        return self.pin(c.a, c.b) if c.pin else self.parts(c.a, c.b)

    def shared(self, a, b):
        return set(self.lk.components[a].joints) & set(self.lk.components[b].joints)

    def parts(self, a, b):
        """Clearance between components a and b per pose."""
        return core_distance(self.X, self.idx[a], self.idx[b]) - 2 * self.R

    def pin(self, p, d):
        """Clearance between the keep-out disc of pin p (its hardware's, or the bare pin
        for a motor shaft) and component d per pose."""
        return core_distance(self.X, [self.lk.joint_index(p)], self.idx[d]) - self.r(p) - self.R

    def r(self, p):
        return self.rs if p in self.shafts else self.rh

    def pins(self, p, q):
        """Clearance between the keep-out discs of pins p and q per pose."""
        k = [self.lk.joint_index(x) for x in (p, q)]
        return core_distance(self.X, k[:1], k[1:]) - self.r(p) - self.r(q)

    def margin(self, p, head_down=False):
        """(below, above) layers the hardware of pin p reaches beyond its span (its bolt
        head up, or down)."""
        m = (0, 0) if p in self.shafts else self.reach
        return m[::-1] if head_down else m

    def reach_mm(self, p, head_down):
        """(below, above): how far the hardware of pin p reaches from its stack, in mm."""
        if p in self.shafts:
            return 0.0, 0.0
        head, nut = self.hw["above"], self.hw["below"]
        return (head, nut) if head_down else (nut, head)

    def conflicts(self):
        """Component pairs and (pin, component) pairs that meet at some check pose."""
        edges = set()
        for a, b in itertools.combinations(self.comps, 2):
            if self.shared(a, b) or self.parts(a, b).min() <= 0:
                edges.add((a, b))
        blocks = set()
        for p in self.lk.pins:
            for d in self.comps:
                if p not in self.lk.components[d].joints and self.pin(p, d).min() <= 0:
                    blocks.add((p, d))
        pairs = {(p, q) for p, q in itertools.combinations(self.lk.pins, 2)
                 if self.pins(p, q).min() <= 0}
        return edges, blocks, pairs


def check_layering(lk, lay, brute):
    """Assert that `lay` is collision free by the brute-force checker."""
    comps = brute.comps
    assert set(lay.layer) == set(comps)
    assert lay.count == max(lay.layer.values()) + 1
    assert all(0 <= v < lay.count for v in lay.layer.values())
    worst = np.inf
    for a, b in itertools.combinations(comps, 2):
        if lay.layer[a] != lay.layer[b]:
            continue
        assert not brute.shared(a, b), f"{a} and {b} share a joint and a layer"
        d = brute.parts(a, b).min()
        assert d > 0, f"{a} and {b} on layer {lay.layer[a]} collide (clearance {d})"
        worst = min(worst, d)
    fab = lk.fabrication
    pitch = fab.thickness + fab.layer_gap
    for p in lk.pins:
        members = lk.components_of(p)
        lo = min(lay.layer[c] for c in members)
        hi = max(lay.layer[c] for c in members)
        assert lay.pins[p] == (lo, hi)
        # in z: the pin from the bottom of layer lo to the top of layer hi; its hardware
        # below and above that (none at a motor shaft)
        z_lo, z_hi = lo * pitch, hi * pitch + fab.thickness
        bolt = p not in brute.shafts
        hw = brute.hw
        below, above = brute.reach_mm(p, p in lay.heads_down)
        k = lk.joint_index(p)
        used = {lay.layer[c] for c in members}
        for d in comps:
            if d in members:
                continue
            z0 = lay.layer[d] * pitch
            z1 = z0 + fab.thickness
            if z1 > z_lo and z0 < z_hi:  # the layers the pin passes through
                # a spacer ring (bar_width/2) where the pin crosses a layer of none of
                # its components
                r = brute.R if lay.layer[d] not in used else brute.rp
                clr = (core_distance(brute.X, [k], brute.idx[d]) - r - brute.R).min()
                assert clr > 0, f"pin {p} (layers {lo}..{hi}) passes through {d} ({clr})"
            if bolt and (z1 > z_lo - below and z0 < z_lo or z1 > z_hi and
                         z0 < z_hi + above):  # the nut or the head is at d's height
                clr = (core_distance(brute.X, [k], brute.idx[d]) - hw["radius"] - brute.R).min()
                assert clr > 0, f"the hardware of pin {p} (layers {lo}..{hi}) hits {d} ({clr})"
            if z1 > z_lo - below and z0 < z_hi + above:
                worst = min(worst, brute.pin(p, d).min())
    # pins against pins: the bodies at each pin (in z: the pin with its spacer rings, the
    # head above and the nut below) of two pins at the same height stay apart
    bodies = {}
    for p in lk.pins:
        lo, hi = lay.pins[p]
        z_lo, z_hi = lo * pitch, hi * pitch + fab.thickness
        below, above = brute.reach_mm(p, p in lay.heads_down)
        b = [(z_lo, z_hi, brute.rs)]
        if p not in brute.shafts:
            b += [(z_hi, z_hi + above, brute.hw["radius"]),
                  (z_lo - below, z_lo, brute.hw["radius"])]
        bodies[p] = b
    for p, q in itertools.combinations(lk.pins, 2):
        d = core_distance(brute.X, [lk.joint_index(p)], [lk.joint_index(q)]).min()
        for za, zb, ra in bodies[p]:
            for zc, zd, rb in bodies[q]:
                if zb > zc and zd > za:
                    assert d - ra - rb > 0, f"pins {p} and {q} collide ({d - ra - rb})"
        (pb, pa), (qb, qa) = (brute.margin(x, x in lay.heads_down) for x in (p, q))
        if max(lay.pins[p][0] - pb, lay.pins[q][0] - qb) <= min(lay.pins[p][1] + pa,
                                                                lay.pins[q][1] + qa):
            worst = min(worst, brute.pins(p, q).min())  # stacks that share a layer
    for k, (z0, z1) in enumerate(lay.z):
        assert z0 == pytest.approx(k * (fab.thickness + fab.layer_gap))
        assert z1 == pytest.approx(z0 + fab.thickness)
    tool = lay.min_clearance is not None and "tool:" in lay.min_clearance.b + lay.min_clearance.a
    if lay.min_clearance is not None and not tool:  # (a pen's path: see test_tools)
        # the reported minimum is a sampled value, at least the worst found by brute force
        # over more poses, and the continuous bound is below both and positive
        assert lay.min_clearance.value >= worst - 1e-9
        assert 0 < lay.clearance_bound <= worst + 1e-9
    return worst


def rules_hold(grid, ci, edges, blocks, members, pinned=None, margin=None, pairs=()):
    """Which rows of `grid` (assignments: a layer per component, columns by `ci`) keep
    every rule: edges on different layers, pinned layers, blocked components beyond the
    pin's reach (`margin`: pin -> (below, above)), and pin pairs whose reaches share no
    layer."""
    margin = margin or {}
    E = np.array([(ci[a], ci[b]) for a, b in edges], dtype=int).reshape(-1, 2)
    ok = np.all(grid[:, E[:, 0]] != grid[:, E[:, 1]], axis=1)
    for c, k in (pinned or {}).items():
        ok &= grid[:, ci[c]] == k

    def reach(p):
        m = [ci[c] for c in members[p]]
        eb, ea = margin.get(p, (0, 0))
        return grid[:, m].min(axis=1) - eb, grid[:, m].max(axis=1) + ea

    for p, d in blocks:
        lo, hi = reach(p)
        ok &= (grid[:, ci[d]] < lo) | (grid[:, ci[d]] > hi)
    for p, q in pairs:
        (a0, a1), (b0, b1) = reach(p), reach(q)
        ok &= (a1 < b0) | (b1 < a0)
    return ok


def brute_minimum(comps, edges, blocks, members, pinned=None, margin=None, pairs=()):
    """Fewest layers and least span among them, by enumerating every assignment;
    `margin`: pin -> (below, above), the layers its hardware reaches beyond its span;
    `pairs`: pin pairs whose reaches must not share a layer."""
    pinned = pinned or {}
    margin = margin or {}
    C = len(comps)
    ci = {c: i for i, c in enumerate(comps)}
    spread = 1 + max((v[0] for v in margin.values()), default=0) + max(
        (v[1] for v in margin.values()), default=0)
    top = max(pinned.values(), default=0)
    for L in range(top + 1, top + C * spread + 1):
        if L**C > 3e6:
            raise AssertionError("too many assignments to enumerate")  # pragma: no cover
        grid = np.indices((L,) * C, dtype=np.int8).reshape(C, -1).T
        ok = rules_hold(grid, ci, edges, blocks, members, pinned, margin, pairs)
        if ok.any():
            g = grid[ok]
            span = sum(np.ptp(g[:, [ci[c] for c in members[p]]], axis=1) for p in members)
            return L, int(span.min())
    raise AssertionError("no stack at all")  # pragma: no cover


def loaded(path):
    lk = linkfab.load(path)
    return lk, linkfab.simulate(lk)


# -- bundled designs ----------------------------------------------------------------------


@pytest.mark.xdist_group("bundled-layering")  # one worker computes the layerings once
@pytest.mark.parametrize("path", DESIGNS, ids=[p.stem for p in DESIGNS])
def test_bundled_design_is_confirmed_by_brute_force(path, bundled_layering):
    lk, m = loaded(path)
    brute = Brute(lk, m.angles)
    try:
        lk, m, lay = bundled_layering(path)
    except LayeringError as e:
        check_refusal(lk, brute, e)
        return
    check_layering(lk, lay, brute)
    edges, blocks, pairs = brute.conflicts()
    ours = {(c.a, c.b) for c in lay.conflicts}
    assert edges <= ours  # nothing the brute force sees is missed
    assert blocks <= {(c.a, c.b) for c in lay.pin_conflicts}
    assert pairs <= {(c.a, c.b) for c in lay.pin_pairs}
    for c in lay.conflicts + lay.pin_conflicts + lay.pin_pairs:  # and what we report is real
        if "tool:" in c.a + c.b:  # a pen's path: brute-forced in test_tools
            continue
        assert c.pin == (c not in lay.conflicts)
        if c.kind == "overlap":
            d = brute.at(c.angle).clearance(c)[0]
            assert d == pytest.approx(c.clearance, abs=1e-6)
            assert d <= 1e-9
    if len(lk.components) <= 8:
        members = {p: lk.components_of(p) for p in lk.pins}
        margin = {p: brute.margin(p, p in lay.heads_down) for p in lk.pins}
        assert dict(lay.keepout) == margin  # minimal for the bolt directions chosen
        L, span = brute_minimum(brute.comps, edges, blocks, members, margin=margin,
                                pairs=pairs)
        if lk.tools:  # the pens' paths only add rules (see test_tools)
            assert lay.count >= L
        else:
            assert lay.count == L
            assert lay.span == span
        assert lay.optimal and lay.span_optimal


def check_refusal(lk, brute, err):
    """A refusal names rules that are real (by brute force) and cannot all hold (by
    enumeration over the components they involve)."""
    assert err.conflicts, str(err)
    involved = set(err.pinned)
    for c in err.conflicts:
        assert f"'{c.b}'" in str(err) or not str(err)
        if c.kind == "joint":
            assert brute.shared(c.a, c.b)
        else:
            assert f"sample {c.sample}" in str(err) or not str(err)
            assert brute.at(c.angle).clearance(c)[0] <= 1e-9
        if c.pin and c.b in lk.pins:  # a pin pair
            involved |= set(lk.components_of(c.a)) | set(lk.components_of(c.b))
        else:
            involved |= set(lk.components_of(c.a)) | {c.b} if c.pin else {c.a, c.b}
    comps = sorted(involved)
    assert len(comps) <= 9
    edges = {(c.a, c.b) for c in err.conflicts if not c.pin}
    blocks = {(c.a, c.b) for c in err.conflicts if c.pin and c.b not in lk.pins}
    pairs = {(c.a, c.b) for c in err.conflicts if c.pin and c.b in lk.pins}
    pins = {p for p, _ in blocks} | {x for pq in pairs for x in pq}
    members = {p: [x for x in lk.components_of(p) if x in involved] for p in pins}
    margin = {p: brute.margin(p) for p in pins}
    ci = {c: i for i, c in enumerate(comps)}
    C = len(comps)
    # the rules without the hardware margins first (any stack obeying the rules with
    # them obeys these too): enough layers for any stack under the pinned layers
    top = max(err.pinned.values(), default=-1) + 1 + C - len(err.pinned)
    grid = np.indices((top,) * C, dtype=np.int16).reshape(C, -1).T
    ok = rules_hold(grid, ci, edges, blocks, members, err.pinned, None, pairs)
    if ok.any() and any(map(any, margin.values())):  # then with the margins: spread
        # such a stack's layers apart (without pinned layers, that always works) and
        # check every rule again
        spread = 1 + max(m[0] for m in margin.values()) + max(m[1] for m in margin.values())
        g = grid[ok][:2000]
        g = np.argsort(np.argsort(g, axis=1, kind="stable"), axis=1) * spread
        ok = rules_hold(g, ci, edges, blocks, members, err.pinned, margin, pairs)
    assert not ok.any(), "the rules named can all hold"


@pytest.mark.xdist_group("bundled-layering")  # one worker computes the layerings once
def test_strandbeest_layers(bundled_layering):
    # three leg modules: with every bolt head up each needs 6 layers (one left free for
    # the nuts; a Jansen leg needs 5 with one bolt turned over, but the 18 bolts are too
    # many to try every direction), the modules cannot share layers (their frames
    # coincide), and the hardware of one module reaches into the layer next to it: one
    # free layer between modules; timing is in tests/bench/bench_build.py
    jansen = bundled_layering(ROOT / "designs" / "jansen-leg.toml")[2]
    assert jansen.count == 5 and jansen.optimal and jansen.directions_optimal
    assert len(jansen.heads_down) == 1 and () not in jansen.layers
    lk, _, lay = bundled_layering(ROOT / "designs" / "strandbeest-3leg.toml")
    assert lay.count == 3 * 6 + 2 and lay.optimal
    assert not lay.heads_down and not lay.directions_optimal
    spans = []
    for n in (1, 2, 3):
        legs = sorted({lay.layer[c] for c in lk.components if c.endswith(str(n))})
        spans.append((legs[0], legs[-1]))
        assert legs[-1] - legs[0] == 5
    spans.sort()
    assert all(b[0] - a[1] == 2 for a, b in itertools.pairwise(spans))


# -- fixtures ----------------------------------------------------------------------------


def test_crossing_bars_end_on_different_layers_and_pin_is_not_swept():
    lk = linkfab.load(FIX / "layers-crossing.toml")
    m = linkfab.simulate(lk)
    lay = layers.assign_layers(lk, m)
    brute = Brute(lk, m.angles)
    check_layering(lk, lay, brute)
    assert lay.layer["crank1"] != lay.layer["crank2"]
    cross = [c for c in lay.conflicts if {c.a, c.b} == {"crank1", "crank2"}]
    assert cross and cross[0].kind == "overlap" and cross[0].clearance <= 0
    # crank2 sweeps over pin O1, so it is kept outside O1's span (frame..crank1)
    pin = [c for c in lay.pin_conflicts if (c.a, c.b) == ("O1", "crank2")]
    assert pin and pin[0].clearance <= 0
    assert brute.pin("O1", "crank2").min() <= 0
    lo, hi = lay.pins["O1"]
    assert not lo <= lay.layer["crank2"] <= hi
    # the frame sits in the middle: 3 layers, span 2 (crank1 | frame | crank2)
    assert lay.count == 3 and lay.span == 2 and lay.layer["frame"] == 1
    assert lay.optimal and lay.span_optimal


def test_collision_between_samples_is_found():
    lk = linkfab.load(FIX / "layers-between-samples.toml")
    m = linkfab.simulate(lk)
    assert m.samples == 4
    # at the four samples the crank never touches the post ...
    at_samples = Brute(lk, m.angles)
    at_samples.X = m.positions
    assert at_samples.parts("crank", "post").min() > 0
    # ... but between samples 0 and 1 it sweeps over it
    lay = layers.assign_layers(lk, m)
    c = [c for c in lay.conflicts if {c.a, c.b} == {"crank", "post"}]
    assert c, lay.conflicts
    assert c[0].sample == 0 and 0 < c[0].angle < math.pi / 2
    assert lay.layer["crank"] != lay.layer["post"]
    assert lay.closed and lay.refined >= 4
    check_layering(lk, lay, Brute(lk, m.angles))


def test_near_miss_is_resolved_by_refinement_not_refused():
    # a post just outside the crank's sweep: with 12 samples the growth by the step
    # displacement alone would forbid sharing a layer; refinement proves it apart.
    text = (FIX / "layers-between-samples.toml").read_text()
    text = text.replace("P1 = [14.0, 14.0]", "P1 = [27.6, 27.6]").replace(
        "P2 = [16.0, 16.0]", "P2 = [29.6, 29.6]"
    ).replace("samples = 4", "samples = 12")
    lk = linkfab.loads(text)
    m = linkfab.simulate(lk)
    brute = Brute(lk, m.angles)
    gap = brute.parts("crank", "post").min()
    assert 0 < gap < 2.0  # the crank end passes within 2 mm of the post
    lay = layers.assign_layers(lk, m)
    assert not any({c.a, c.b} == {"crank", "post"} for c in lay.conflicts)
    assert lay.count == 2
    assert lay.refined > 12
    check_layering(lk, lay, brute)


def test_infeasible_pinned_layers_are_refused_by_name():
    lk = linkfab.load(FIX / "layers-pinned-infeasible.toml")
    with pytest.raises(LayeringError) as e:
        layers.assign_layers(lk)
    msg = str(e.value)
    m = linkfab.simulate(lk)
    brute = Brute(lk, m.angles)
    first = int(np.argmax(brute.pin("O1", "crank2")[: m.samples] <= 0))  # at the samples
    assert first > 0
    assert "pinned" in msg and "'O1'" in msg and "'crank2'" in msg and f"sample {first}" in msg
    assert [(c.a, c.b) for c in e.value.conflicts] == [("O1", "crank2")]
    check_refusal(lk, brute, e.value)


def test_pinned_pair_on_one_layer_is_refused_by_name():
    text = (FIX / "layers-pinned-infeasible.toml").read_text()
    lk = linkfab.loads(text.replace("layer = 2\n", "layer = 1\n").replace("layer = 0\n", ""))
    with pytest.raises(LayeringError, match="'crank1' and 'crank2' meet at sample") as e:
        layers.assign_layers(lk)
    assert "both pinned to layer 1" in str(e.value)
    assert e.value.pinned == {"crank1": 1, "crank2": 1}
    lk = linkfab.loads(text.replace("layer = 2\n", "layer = 0\n"))
    with pytest.raises(LayeringError, match="'frame' and 'crank1' share joint 'O1'"):
        layers.assign_layers(lk)


def test_infeasible_pinning_through_a_free_part_names_the_rules():
    # frame pinned to 0 and crank2 to 1: crank1 (free) can go on no layer, since pin O1
    # would then span layer 1, which crank2 sweeps over
    text = (FIX / "layers-pinned-infeasible.toml").read_text().replace("layer = 2\n", "")
    lk = linkfab.loads(text)
    with pytest.raises(LayeringError) as e:
        layers.assign_layers(lk)
    assert e.value.pinned == {"frame": 0, "crank2": 1}
    assert {(c.a, c.b) for c in e.value.conflicts} == {("frame", "crank1"), ("O1", "crank2")}
    check_refusal(lk, Brute(lk, linkfab.simulate(lk).angles), e.value)


def test_no_stack_at_all_is_refused_with_an_irreducible_set_of_rules():
    lk = linkfab.load(FIX / "layers-two-legs-one-crank.toml")
    m = linkfab.simulate(lk)
    with pytest.raises(LayeringError, match="no collision-free stack of layers exists") as e:
        layers.assign_layers(lk, m)
    assert e.value.pinned == {}
    assert all(c.pin for c in e.value.conflicts)  # only pins sweeping over parts
    assert {c.a for c in e.value.conflicts} <= {"O", "A1", "A2"}
    brute = Brute(lk, m.angles)
    check_refusal(lk, brute, e.value)
    # irreducible: without any one of the rules named, a stack of those parts exists
    rules = e.value.conflicts
    for drop in range(len(rules)):
        rest = type(e.value)("")
        rest.conflicts = rules[:drop] + rules[drop + 1 :]
        rest.pinned = {}
        with pytest.raises(AssertionError, match="can all hold"):
            check_refusal(lk, brute, rest)


def test_pinned_layers_are_respected():
    path = FIX / "layers-crossing.toml"
    text = path.read_text().replace(
        '[components.crank2]\njoints = ["O2", "A2"]\n',
        '[components.crank2]\njoints = ["O2", "A2"]\nlayer = 4\n',
    )
    lk = linkfab.loads(text)
    m = linkfab.simulate(lk)
    lay = layers.assign_layers(lk, m)
    assert lay.layer["crank2"] == 4
    assert lay.count == 5
    check_layering(lk, lay, Brute(lk, m.angles))
    # frame right below crank2 keeps O2 short; crank1 below the frame (O1 must not
    # pass crank2's layer, and crank2 sweeps over O1)
    assert lay.layer["frame"] == 3 and lay.layer["crank1"] == 2 and lay.span == 2
    assert lay.layers[0] == () and lay.layers[1] == ()


def four_legs():
    """Four Jansen legs side by side (32 components), each with its own frame and crank,
    neighbours overlapping."""
    import tomllib

    src = ROOT / "designs" / "jansen-leg.toml"
    d = tomllib.loads(src.read_text())
    out = ["format = 1", 'name = "four legs"', "[joints]"]
    for i in range(4):
        out += [f"{n}{i} = [{x + 45.0 * i!r}, {y!r}]" for n, (x, y) in d["joints"].items()]
    for i in range(4):
        for c, v in d["components"].items():
            joints = ", ".join(f'"{j}{i}"' for j in v["joints"])
            out += [f"[components.{c}{i}]", f"joints = [{joints}]"]
            if v.get("fixed"):
                out.append("fixed = true")
    for i in range(4):
        out += ["[[motors]]", f'joint = "O{i}"', f'drives = "crank{i}"', f"phase = {90.0 * i}"]
    lk = linkfab.loads("\n".join(out) + "\n[motion]\nsamples = 360\n")
    return lk, linkfab.simulate(lk)


def test_more_than_thirty_components_exactly():
    # the clique bound is 8 but 17 layers are needed (the hardware of the pins keeps
    # neighbouring legs apart): the search proves it (the least span for 17 layers is
    # left to the time limit)
    lk, m = four_legs()
    lay = layers.assign_layers(lk, m)
    assert len(lk.components) == 32
    assert lay.optimal and lay.method == "search"
    prob = layers.problem(lk, layers.sweep(lk, m.angles, m.positions))
    assert layers_solve.lower_bound(prob) == 8
    assert lay.count == 17
    check_layering(lk, lay, Brute(lk, m.angles[::4]))


def test_heuristic_when_the_search_runs_out_of_time(monkeypatch):
    lk, m = four_legs()
    monkeypatch.setattr(layers_solve, "SEARCH_NODES", 0)
    lay = layers.assign_layers(lk, m)
    assert lay.method == "heuristic"
    assert not lay.optimal and not lay.span_optimal
    assert lay.count >= 17
    check_layering(lk, lay, Brute(lk, m.angles[::4]))


def test_search_matches_enumeration_on_random_problems():
    # the exact search against enumeration on random small conflict/pin structures
    rng = np.random.default_rng(7)
    seen = {"feasible": 0, "infeasible": 0, "pinned": 0, "margins": 0, "pairs": 0, "turned": 0}
    for trial in range(160):
        C = int(rng.integers(3, 7 if trial % 4 < 2 else 6))
        comps = tuple(f"c{i}" for i in range(C))
        pins = []
        for _ in range(int(rng.integers(1, 5))):
            k = int(rng.integers(2, min(C, 3) + 1))
            pins.append(tuple(sorted(rng.choice(C, k, replace=False).tolist())))
        E = {(a, b) for m in pins for a, b in itertools.combinations(m, 2)}
        for a, b in itertools.combinations(range(C), 2):
            if rng.random() < 0.25:
                E.add((a, b))
        B = set()
        for p, m in enumerate(pins):
            for d in range(C):
                if d not in m and rng.random() < 0.45:
                    B.add((p, d))
                    E |= {tuple(sorted((d, c))) for c in m}
        E = sorted(E)
        B = sorted(B)
        pinned = {}
        if trial % 2 == 0:
            for c in rng.choice(C, int(rng.integers(1, 3)), replace=False).tolist():
                pinned[c] = int(rng.integers(0, 3))
        # hardware reaching (below, above) layers beyond a pin's span, in half the trials
        margin = [tuple(rng.integers(0, 3, 2).tolist()) if trial % 4 >= 2 else (0, 0)
                  for _ in pins]
        # pin pairs whose stacks (with the margins) may not share a layer
        PP = [(p, q) for p, q in itertools.combinations(range(len(pins)), 2)
              if trial % 8 >= 4 and rng.random() < 0.4]
        prob = layers_solve.Problem(
            comps,
            np.array(E, int).reshape(-1, 2),
            tuple(layers.Conflict(comps[a], comps[b], "overlap", 0, 0.0, -1.0) for a, b in E),
            tuple(f"p{i}" for i in range(len(pins))),
            tuple(np.array(m) for m in pins),
            np.array(B, int).reshape(-1, 2),
            tuple(
                layers.Conflict(f"p{p}", comps[d], "overlap", 0, 0.0, -1.0, pin=True)
                for p, d in B
            ),
            pinned,
            tuple(margin),
            np.array(PP, int).reshape(-1, 2),
            tuple(layers.Conflict(f"p{p}", f"p{q}", "overlap", 0, 0.0, -1.0, pin=True)
                  for p, q in PP),
        )
        members = {f"p{i}": [comps[c] for c in m] for i, m in enumerate(pins)}
        edges = {(comps[a], comps[b]) for a, b in E}
        blocks = {(f"p{p}", comps[d]) for p, d in B}
        seen["pinned"] += bool(pinned)
        seen["margins"] += any(map(any, margin))
        seen["pairs"] += bool(PP)
        try:
            L, span = brute_minimum(
                list(comps), edges, blocks, members, {comps[c]: k for c, k in pinned.items()},
                {f"p{i}": e for i, e in enumerate(margin)},
                [(f"p{p}", f"p{q}") for p, q in PP],
            )
        except AssertionError:
            with pytest.raises(LayeringError):
                layers_solve.solve(prob)
            seen["infeasible"] += 1
            continue
        seen["feasible"] += 1
        sol = layers_solve.solve(prob)
        assert int(sol.layer.max()) + 1 == L
        assert layers_solve.total_span(prob, sol.layer) == span
        assert layers_solve.violations(prob, sol.layer) == ([], [], [])
        assert all(sol.layer[c] == k for c, k in pinned.items())
        assert sol.optimal and sol.span_optimal
        # bolt directions: each pin's margin may be turned over; the fewest layers over
        # every choice, by enumeration
        turned, best, proven = layers_solve.turn_bolts(prob, sol)
        assert proven
        asym = [i for i, e in enumerate(margin) if e[0] != e[1]]
        counts = []
        for flips in itertools.product((False, True), repeat=len(asym)):
            m = dict(enumerate(margin))
            m.update({i: margin[i][::-1] for i, f in zip(asym, flips) if f})
            try:
                counts.append(brute_minimum(
                    list(comps), edges, blocks, members,
                    {comps[c]: k for c, k in pinned.items()},
                    {f"p{i}": e for i, e in m.items()}, [(f"p{p}", f"p{q}") for p, q in PP])[0])
            except AssertionError:
                pass
        assert int(best.layer.max()) + 1 == min(counts) <= L
        assert layers_solve.violations(turned, best.layer) == ([], [], [])
        assert all(best.layer[c] == k for c, k in pinned.items())
        seen["turned"] += min(counts) < L
    assert min(seen.values()) >= 5, seen


# -- API details ---------------------------------------------------------------------------


def test_motion_argument_is_validated_and_used():
    lk = linkfab.load(FIX / "layers-crossing.toml")
    m = linkfab.simulate(lk, samples=90)
    lay = layers.assign_layers(lk, m)
    assert lay.samples == 90
    assert all(c.sample < 90 for c in lay.conflicts)  # conflicts index this motion's samples
    with pytest.raises(DesignError, match="unbatched"):
        layers.assign_layers(lk, linkfab.simulate(lk, samples=8, initial=lk.initial[None]))
    other = linkfab.load(FIX / "layers-between-samples.toml")
    with pytest.raises(DesignError):
        layers.assign_layers(lk, linkfab.simulate(other))


def test_open_profile_does_not_wrap():
    text = (FIX / "layers-crossing.toml").read_text().replace(
        "samples = 180", "angles = [0.0, 10.0, 20.0, 30.0]"
    )
    lk = linkfab.loads(text)
    lay = layers.assign_layers(lk)
    assert not lay.closed
    assert lay.samples == 4


# -- CLI -------------------------------------------------------------------------------------


def test_cli_layers_prints_json_and_plot(tmp_path, capsys):
    out_json = tmp_path / "l.json"
    out_png = tmp_path / "l.png"
    rc = main(["layers", str(FIX / "layers-crossing.toml"), "--json", str(out_json),
               "--plot", str(out_png), "--samples", "120"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "3 layers (proven minimal)" in text
    assert "O1" in text and "0–1" in text or "1–2" in text
    data = json.loads(out_json.read_text())
    lk = linkfab.load(FIX / "layers-crossing.toml")
    lay = layers.assign_layers(lk, linkfab.simulate(lk, samples=120))
    assert data["count"] == 3 and data["components"] == dict(lay.layer)
    assert data["pins"]["O1"]["layers"] == list(lay.pins["O1"])
    assert data["layers"][1]["z"] == [3.5, 6.5]
    assert data["samples"] == 120
    assert {(c["a"], c["b"]) for c in data["pin_conflicts"]} == {("O1", "crank2")}
    for p, (below, above) in lay.keepout.items():
        assert data["pins"][p]["hardware_layers"] == {"below": below, "above": above}
    assert [(c["a"], c["b"]) for c in data["pin_pairs"]] == [(c.a, c.b) for c in lay.pin_pairs]
    assert "hardware" in text and "pin pair" in text
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_layers_reports_minimal_clearance(capsys):
    rc = main(["layers", str(FIX / "layers-between-samples.toml")])
    text = capsys.readouterr().out
    assert rc == 0
    assert "minimal clearance on a layer: 11.799 mm between 'frame' and 'post'" in text
    assert "guaranteed over the continuous motion" in text


def test_cli_layers_exit_codes(tmp_path, capsys):
    assert main(["layers", str(FIX / "layers-pinned-infeasible.toml")]) == 1
    err = capsys.readouterr().err
    assert "'O1'" in err and "'crank2'" in err and "Traceback" not in err
    assert main(["layers", str(tmp_path / "missing.toml")]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 1\n")
    assert main(["layers", str(bad)]) == 2
    assert not (tmp_path / "x.json").exists()


def test_cli_layers_shows_the_hardware_room(capsys):
    assert main(["layers", str(ROOT / "designs" / "jansen-leg.toml")]) == 0
    text = capsys.readouterr().out
    assert "5 layers (proven minimal)" in text and "(empty)" not in text
    rows = {line.split()[0]: line for line in text.splitlines()
            if line.startswith(("O ", "A ", "B "))}
    assert "none" in rows["O"] and "-2 +1" in rows["B"]  # motor shaft; M3 bolt kit
    assert "-1 +2 head down" in rows["A"]  # turned over: one layer fewer


@pytest.mark.xdist_group("bundled-layering")  # one worker computes the layerings once
def test_a_busy_machine_gets_the_same_stack(monkeypatch, bundled_layering):
    """The search's budgets are work, not seconds: with a clock that jumps 100 s at each
    reading (a machine that is busy elsewhere) the stacks are those of a quiet run."""
    quiet = {p: bundled_layering(ROOT / "designs" / f"{p}.toml")[2]
             for p in ("jansen-leg", "klann-walker", "watt-six-bar")}
    clock = iter(range(0, 10**9, 100))
    monkeypatch.setattr(time, "perf_counter", lambda: float(next(clock)))
    monkeypatch.setattr(time, "monotonic", lambda: float(next(clock)))
    for p, q in quiet.items():
        lk, m, _ = bundled_layering(ROOT / "designs" / f"{p}.toml")
        busy = layers.assign_layers(lk, m)
        assert busy.optimal and busy.directions_optimal and busy.span_optimal, p
        assert (dict(busy.layer), dict(busy.pins), busy.heads_down) == (
            dict(q.layer), dict(q.pins), q.heads_down), p
