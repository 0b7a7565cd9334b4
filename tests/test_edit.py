"""linkfab.edit: spec parsing and refusals, exact Jacobians of every objective term,
path recovery, enclosure shrink, stopping at the margin, joint moves, the CLI."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.editing.editor import EditProblem, edit, loads_spec, read_spec, spec_from_dict
from linkfab.editing.terms import triangle_margins
from linkfab.errors import DesignError, EditError

ROOT = Path(__file__).resolve().parents[1]
JANSEN = ROOT / "designs" / "jansen-leg.toml"
FIX = ROOT / "tests" / "fixtures"


@pytest.fixture(scope="module")
def leg():
    return linkfab.load(JANSEN)


@pytest.fixture(scope="module")
def foot(leg):
    """The Jansen leg's foot path, (n, 2)."""
    return linkfab.simulate(leg).joint("G")


def _moved(lk, moves: dict[str, tuple[float, float]]):
    x = lk.initial.copy()
    for j, p in moves.items():
        x[lk.joint_index(j)] = p
    return lk.replace(initial=x)


def _box_area(m, joints=None) -> float:
    P = m.positions if joints is None else m.positions[:, joints]
    P = P.reshape(-1, 2)
    w, h = P.max(0) - P.min(0)
    return float(w * h)


# -- the spec format ---------------------------------------------------------------------


def test_example_file_parses_to_its_values():
    s = read_spec(FIX / "edit-example.toml")
    (t,) = s.targets
    assert t.joint == "G" and t.points == ((-40.0, -90.0), (-20.0, -88.0)) and t.samples == (0, 45)
    assert t.weight == 1.0 and t.tolerance == 0.01
    (p,) = s.preserves
    assert (p.joint, p.samples, p.tolerance) == ("G", (100, 180), 0.5)
    (mv,) = s.moves
    assert (mv.joint, mv.to) == ("C", (-60.0, 10.0))
    assert s.enclosure.min == (-120.0, -100.0) and s.enclosure.max == (20.0, 40.0)
    assert s.enclosure.shrink is None
    assert s.limits.free == ("C", "D", "E") and s.limits.margin == 0.05
    assert s.limits.bar_length == (5.0, 120.0)
    assert s.source.endswith("edit-example.toml")
    # the same structure as a dict gives the same spec
    import tomllib

    d = tomllib.loads((FIX / "edit-example.toml").read_text())
    s2 = spec_from_dict(d, source=s.source)
    assert s2 == s


@pytest.mark.parametrize(
    "text, words",
    [
        ("[[target]]\njoint = 'G'\npoint = [[0.0, 0.0]]", ["unknown key 'point'", "[[target]] #1"]),
        ("[[preserve]]\njoint = 'G'\n[limit]\nmargin = 0.1", ["unknown key 'limit'", "top level"]),
        (
            "[[preserve]]\njoint = 'G'\n[limits]\nmargins = 0.1",
            ["unknown key 'margins'", "[limits]"],
        ),
        ("[enclosure]\nmin = [0.0, 0.0]\nmax = [1.0, 1.0]\nsize = 3", ["unknown key 'size'"]),
        ("[[move]]\njoint = 'C'\nto = [1.0, 2.0]\nby = 3", ["unknown key 'by'", "[[move]] #1"]),
        (
            "[[target]]\njoint = 'G'\npoints = [[0.0, 0.0], [1.0, 1.0]]\nsamples = [3]",
            ["one sample index per point"],
        ),
        (
            "[[target]]\njoint = 'G'\npoints = [[0.0, 0.0]]\nsamples = [-1]",
            ["samples[0]", "integer >= 0"],
        ),
        ("[[target]]\njoint = 'G'\npoints = [[0.0, 'x']]", ["points[0]", "must be a number"]),
        ("[[target]]\njoint = 'G'\npoints = []", ["non-empty list"]),
        ("[[target]]\njoint = 'G'\npoints = [[0.0, 0.0]]\nweight = 0", ["weight must be > 0"]),
        ("[[preserve]]\njoint = 'G'\ntolerance = -1.0", ["tolerance must be > 0"]),
        (
            "[enclosure]\nmin = [0.0, 5.0]\nmax = [1.0, 1.0]",
            ["min y = 5.0 is not below max y = 1.0"],
        ),
        ("[enclosure]\nmin = [0.0, 0.0]", ["needs both 'min' and 'max'"]),
        ("[enclosure]\nshrink = 0.8\nmin = [0.0, 0.0]\nmax = [1.0, 1.0]", ["either min and max"]),
        ("[enclosure]\nshrink = 1.5", ["shrink must be in (0, 1]"]),
        ("[[preserve]]\njoint = 'G'\n[limits]\nmargin = 1.0", ["margin must be in (0, 1)"]),
        ("[[preserve]]\njoint = 'G'\n[limits]\nbar_length = [50.0, 10.0]", ["shortest < longest"]),
        ("[[preserve]]\njoint = 'G'\n[limits]\nfree = ['C', 'C']", ["'C' twice"]),
        ("[[preserve]]\njoint = 'G'\n[solver]\nrounds = 0", ["rounds must be a positive integer"]),
        ("[target]\njoint = 'G'", ["array of tables [[target]]"]),
        ("[limits]\nmargin = 0.1", ["asks for nothing"]),
        ("[[target]]\njoint = 'G'\npoints = [[0.0, 0.0]", ["malformed TOML"]),
    ],
)
def test_bad_spec_refused_by_name(text, words):
    with pytest.raises(EditError) as e:
        loads_spec(text, source="edits.toml")
    msg = str(e.value)
    assert msg.startswith("edits.toml: ")
    for w in words:
        assert w in msg, msg
    assert isinstance(e.value, DesignError)


@pytest.mark.parametrize(
    "spec, words",
    [
        (
            {"target": [{"joint": "Q", "points": [[0.0, 0.0]]}]},
            ["[[target]] #1", "unknown joint 'Q'"],
        ),
        ({"preserve": [{"joint": "G"}, {"joint": "Z"}]}, ["[[preserve]] #2", "unknown joint 'Z'"]),
        ({"move": [{"joint": "K", "to": [0.0, 0.0]}]}, ["[[move]] #1", "unknown joint 'K'"]),
        ({"preserve": [{"joint": "G"}], "limits": {"free": ["C", "X"]}}, ["[limits] free", "'X'"]),
        ({"enclosure": {"shrink": 0.9, "joints": ["G", "W"]}}, ["[enclosure] joints", "'W'"]),
        # impossible specs
        (
            {"target": [{"joint": "G", "points": [[0.0, 0.0]], "samples": [360]}]},
            ["sample 360 out of range"],
        ),
        ({"preserve": [{"joint": "G", "samples": [10, 400]}]}, ["sample 400 out of range"]),
        ({"target": [{"joint": "O", "points": [[1.0, 0.0]]}]}, ["joint 'O' cannot change"]),
        (
            {"target": [{"joint": "D", "points": [[1.0, 0.0]]}], "limits": {"free": ["G", "E"]}},
            ["joint 'D' cannot change"],
        ),
        ({"move": [{"joint": "B", "to": [-40.0, -8.0]}]}, ["joint 'B' is on a fixed component"]),
        (
            {"move": [{"joint": "C", "to": [0.0, 0.0]}, {"joint": "C", "to": [1.0, 0.0]}]},
            ["moved twice"],
        ),
        (
            {"preserve": [{"joint": "G"}], "limits": {"bar_length": [5.0, 20.0]}},
            ["bar 'ground'", "neither of its joints may move"],
        ),
        ({"preserve": [{"joint": "G"}], "limits": {"free": []}}, ["no joint may move"]),
        (
            {
                "enclosure": {"min": [-100.0, -100.0], "max": [-10.0, 40.0]},
                "limits": {"free": ["C"]},
            },
            ["joint 'O' cannot move", "outside the box"],
        ),
    ],
)
def test_unknown_joints_and_impossible_specs_refused(leg, spec, words):
    with pytest.raises(EditError) as e:
        edit(leg, spec)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_missing_edit_file(tmp_path):
    with pytest.raises(EditError, match="no such edit file"):
        read_spec(tmp_path / "nope.toml")


# -- the least-squares problem -----------------------------------------------------------


_ALL_TERMS = {
    "target": [
        {"joint": "G", "points": [[-40.0, -90.0], [-20.0, -88.0]], "samples": [0, 45]},
        {"joint": "G", "points": [[-30.0, -95.0], [-60.0, -70.0]]},  # closest samples
    ],
    "preserve": [
        {"joint": "G", "samples": [100, 180], "tolerance": 0.5},
        {"joint": "E", "samples": [300, 20]},
    ],  # wraps past the last sample
    "enclosure": {"min": [-100.0, -90.0], "max": [10.0, 30.0]},
    "limits": {"margin": 0.05, "bar_length": [20.0, 60.0]},
}


def _z(pb, seed=1, sd=0.05):
    return pb.z_original + np.random.default_rng(seed).normal(0.0, sd, pb.V)


@pytest.mark.parametrize(
    "spec",
    [_ALL_TERMS, {"preserve": [{"joint": "G", "tolerance": 1.0}], "enclosure": {"shrink": 0.85}}],
    ids=["targets-preserves-box-bars-margin", "shrinking-box"],
)
def test_analytic_jacobian_of_every_term_matches_finite_differences(leg, spec):
    pb = EditProblem(leg, spec_from_dict(spec))
    z = _z(pb)
    if pb.shrink:
        z[pb.nf :] += [2.0, 1.0, -1.0, -2.0]  # a box smaller than the motion: hinges active
    r, J = pb.evaluate(z)
    assert np.all(np.isfinite(r))
    Jfd = pb.fd_jacobian(z, h=1e-6)
    expect = {"preserve", "enclosure", "regularization"} | (
        set() if pb.shrink else {"target", "bar_length", "margin", "barrier"}
    )
    assert expect <= {b.kind for b in pb.blocks}
    for b in pb.blocks:
        if b.kind in expect:  # active rows, or the comparison would be vacuous
            assert np.any(np.abs(r[b.rows]) > 0), f"term {b.name} is inactive"
        err = np.abs(J[b.rows] - Jfd[b.rows]).max()
        scale = max(1.0, np.abs(J[b.rows]).max())
        assert err <= 2e-6 * scale, (b.name, err, scale)
    # the batched FD peer equals the loop over single designs
    np.testing.assert_allclose(pb.fd_jacobian(z, batched=False), Jfd, rtol=0, atol=1e-9)


def test_margins_match_motion_and_the_cosine_law(leg):
    pb = EditProblem(leg, spec_from_dict({"preserve": [{"joint": "G"}]}))
    z = _z(pb, seed=3)
    m = pb.simulate(z)
    mine, _ = triangle_margins(pb.scope, pb.design(z), m.positions)
    np.testing.assert_allclose(mine, m.triangle_margins, rtol=0, atol=1e-12)
    # independent: the angle at x_i between x_j and x_k from positions, vs l̄_ik's triangle
    xb = pb.design(z)
    for c, (i, j, k) in enumerate(pb.triangles):
        d = m.positions[:, j] - m.positions[:, i]
        w = m.positions[:, k] - m.positions[:, i]
        t = np.sum(d * w, -1) / (np.linalg.norm(d, axis=-1) * np.linalg.norm(xb[k] - xb[i]))
        np.testing.assert_allclose(1 - np.abs(t), m.triangle_margins[:, c], atol=1e-9)


def test_lazy_state_jacobian_and_margin_rows_near_the_floor(leg):
    # the rows a term reads from the strided storage equal the whole ∂x/∂z; ∂margin/∂z is
    # formed only below `near` and equals the full computation there, zero above
    from linkfab.editing.terms.base import StateJacobian

    pb = EditProblem(leg, spec_from_dict(_ALL_TERMS))
    z = _z(pb, seed=2)
    m = pb.simulate(z, derivatives=True)
    Jx = StateJacobian(m.jacobian, pb.free, pb.V)
    S = np.array([0, 7, 359, 7])
    full = Jx.full()
    assert full.shape == (360, len(leg.joint_names), 2, pb.V)
    np.testing.assert_array_equal(Jx.rows(S, 7), full[S, 7])
    np.testing.assert_array_equal(full[..., : pb.nf], m.jacobian[..., pb.free, :].reshape(
        full.shape[:3] + (pb.nf,)))
    xb = pb.design(z)
    marg, dfull = triangle_margins(pb.scope, xb, m.positions, full)
    near = float(np.quantile(marg, 0.1))
    marg2, dnear = triangle_margins(pb.scope, xb, m.positions, StateJacobian(
        m.jacobian, pb.free, pb.V), near)
    low = marg < near
    assert 0 < low.sum() < low.size
    np.testing.assert_array_equal(marg2, marg)
    np.testing.assert_allclose(dnear[low], dfull[low], rtol=0, atol=1e-12)
    assert not np.any(dnear[~low])


@pytest.mark.parametrize("design", ["jansen-leg", "chebyshev-lambda", "klann-walker"])
def test_length_coordinates_round_trip_and_their_derivative(design):
    # a free joint placed by a triangle is moved by its two link lengths (a nearly
    # collinear plate's joint by its frame: the Chebyshev lambda's coupler point P)
    from linkfab.editing.coords import LengthCoordinates

    lk = linkfab.load(ROOT / "designs" / f"{design}.toml")
    pb = EditProblem(lk, {"preserve": [{"joint": lk.motion.trace[0]}]})
    C = LengthCoordinates(pb.scope)
    kinds = {lk.joint_names[k]: kind for k, kind, *_ in C.steps}
    if design == "chebyshev-lambda":
        assert kinds["P"] == "rigid" and kinds["C"] == "lengths"
    assert C.active and "lengths" in kinds.values()
    z = pb.z_original
    x = pb.design(z)
    p = C.p_of(z, x)
    np.testing.assert_allclose(C.z_of(p, x), z, rtol=0, atol=1e-10)
    k = next(k for k, kind, *_ in C.steps if kind == "lengths")
    a = 2 * int(np.flatnonzero(pb.free == k)[0])
    i, j = next((st[2], st[3]) for st in C.steps if st[0] == k)
    p2 = p.copy()
    p2[a] += 0.5  # one link 0.5 mm longer: the other stays, the joint moves
    x2 = pb.design(C.z_of(p2, x))
    assert np.linalg.norm(x2[k] - x2[i]) == pytest.approx(np.linalg.norm(x[k] - x[i]) + 0.5)
    assert np.linalg.norm(x2[k] - x2[j]) == pytest.approx(np.linalg.norm(x[k] - x[j]))
    h = 1e-6
    E = h * np.eye(len(p))
    fd = ((C.z_of(p + E, x) - C.z_of(p - E, x)) / (2 * h)).T
    np.testing.assert_allclose(C.dz(x), fd, rtol=0, atol=1e-6)


def test_batched_residuals_and_broken_designs(leg):
    pb = EditProblem(leg, spec_from_dict(_ALL_TERMS))
    zs = np.stack([_z(pb, seed=s, sd=0.03) for s in range(4)])
    rb = pb.residuals(zs)
    for a in range(4):
        np.testing.assert_allclose(rb[a], pb.residuals(zs[a]), rtol=0, atol=1e-12)
    # a crank of 25 mm locks the leg: NaN residuals, infinite cost, in a batch and alone
    pa = EditProblem(leg, spec_from_dict({"preserve": [{"joint": "G"}], "limits": {"free": ["A"]}}))
    z_bad = np.array([25.0, 0.0])
    assert not linkfab.simulate(_moved(leg, {"A": (25.0, 0.0)}), strict=False).complete
    assert np.all(np.isnan(pa.residuals(z_bad)))
    costs = pa.cost(np.stack([pa.z_original, z_bad]))
    assert np.isfinite(costs[0]) and costs[0] == 0.0 and costs[1] == np.inf


def test_one_gauss_newton_step_lowers_the_cost(leg, foot):
    pert = _moved(leg, {"C": (-23.0, 32.0), "F": (-58.5, -28.5)})
    pb = EditProblem(
        pert,
        spec_from_dict(
            {"target": [{"joint": "G", "points": foot.tolist(), "samples": list(range(len(foot)))}]}
        ),
    )
    z = pb.z_original
    c0 = float(pb.cost(z))
    z1, c1 = pb.step(z)
    assert c1 < 0.2 * c0
    assert c1 == pytest.approx(float(pb.cost(z1)), rel=1e-12)


# -- edits -------------------------------------------------------------------------------


def test_recover_the_foot_path_from_its_trajectory(leg, foot):
    free = [leg.joint_index(j) for j in "ACDEFG"]
    rng = np.random.default_rng(1)
    ang = rng.uniform(0, 2 * np.pi, len(free))
    x = leg.initial.copy()
    x[free] += 2.0 * np.c_[np.cos(ang), np.sin(ang)]  # every free joint moved by 2 mm
    pert = leg.replace(initial=x)
    mp = linkfab.simulate(pert)
    assert np.max(np.linalg.norm(mp.joint("G") - foot, axis=-1)) > 10.0
    res = edit(
        pert,
        {"target": [{"joint": "G", "points": foot.tolist(), "samples": list(range(len(foot)))}]},
    )
    assert res.met, res.message
    # independently: the written design file, re-read and simulated
    new = linkfab.loads(res.to_toml())
    assert new == res.linkage
    g = linkfab.simulate(new).joint("G")
    assert np.max(np.linalg.norm(g - foot, axis=-1)) < 0.01
    assert res.after.term("target[1] G").value < 0.01
    assert res.before.term("target[1] G").value > 10.0
    assert np.array_equal(
        new.initial[[new.joint_index("O"), new.joint_index("B")]],
        leg.initial[[leg.joint_index("O"), leg.joint_index("B")]],
    )


def test_closest_sample_target(leg, foot):
    # the foot should dip 2 mm lower somewhere near the middle of its ground stroke
    low = int(np.argmin(foot[:, 1]))
    p = foot[low] + [3.0, -2.0]
    res = edit(leg, {"target": [{"joint": "G", "points": [p.tolist()]}]})
    assert res.met, res.message
    g = linkfab.simulate(res.linkage).joint("G")
    assert np.min(np.linalg.norm(g - p, axis=-1)) < 0.01
    assert np.min(np.linalg.norm(foot - p, axis=-1)) > 1.5


def test_enclosure_shrinks_the_box_and_keeps_the_foot(leg, foot):
    res = edit(leg, read_spec(FIX / "edit-shrink.toml"))
    assert res.met, res.message
    new = linkfab.loads(res.to_toml())
    m0, m1 = linkfab.simulate(leg), linkfab.simulate(new)
    ratio = _box_area(m1) / _box_area(m0)
    assert ratio <= 0.85 + 1e-4
    assert np.max(np.linalg.norm(m1.joint("G") - foot, axis=-1)) < 1.0
    assert float(np.min(m1.margin)) >= 0.01
    assert res.after.term("enclosure").value == pytest.approx(ratio, abs=1e-9)
    w0, h0 = res.before.box[1] - res.before.box[0]
    w1, h1 = res.after.box[1] - res.after.box[0]
    assert w1 * h1 == pytest.approx(_box_area(m1), rel=1e-9) and w0 * h0 > w1 * h1


def test_explicit_enclosure_box(leg, foot):
    m0 = linkfab.simulate(leg)
    P = m0.positions.reshape(-1, 2)
    lo, hi = P.min(0) + [6.0, 0.0], P.max(0) - [0.0, 3.0]  # cut the left and the top
    res = edit(
        leg,
        {
            "enclosure": {"min": lo.tolist(), "max": hi.tolist()},
            "preserve": [{"joint": "G", "tolerance": 1.0}],
        },
    )
    assert res.met, res.message
    P1 = linkfab.simulate(res.linkage).positions.reshape(-1, 2)
    assert np.all(P1 >= lo - 0.01) and np.all(P1 <= hi + 0.01)
    assert np.any(P < lo - 5.0)  # the original did stick out
    assert np.max(np.linalg.norm(linkfab.simulate(res.linkage).joint("G") - foot, axis=-1)) < 1.0


def test_a_target_that_needs_a_locking_linkage_stops_at_the_margin(leg):
    spec = read_spec(FIX / "edit-lock.toml")
    res = edit(leg, spec)
    assert not res.met and res.at_margin
    assert "stopped at the margin" in res.message and "target[1] A" in res.message
    assert dict(res.stopped_by) == {"target[1] A": "margin"}
    m = linkfab.simulate(linkfab.loads(res.to_toml()))  # strict: it must not lock
    assert float(np.min(m.margin)) >= 0.02
    a = res.linkage.initial[leg.joint_index("A")]
    assert np.linalg.norm(a) > 15.5  # the crank did grow towards the target
    # independently: a little further towards (30, 0) breaks the margin or locks
    d = (np.array([30.0, 0.0]) - a) / np.linalg.norm([30.0, 0.0] - a)
    further = linkfab.simulate(_moved(leg, {"A": tuple(a + 0.1 * d)}), strict=False)
    assert not further.complete or float(np.min(further.margin)) < 0.02


def test_drag_a_joint_and_keep_the_foot(leg, foot):
    to = (-22.0, 34.0)
    res = edit(
        leg,
        {"move": [{"joint": "C", "to": list(to)}], "preserve": [{"joint": "G", "tolerance": 0.5}]},
    )
    assert res.met, res.message
    new = res.linkage
    assert tuple(new.initial[new.joint_index("C")]) == to
    dev = np.max(np.linalg.norm(linkfab.simulate(new).joint("G") - foot, axis=-1))
    naive = linkfab.simulate(_moved(leg, {"C": to}))
    naive_dev = np.max(np.linalg.norm(naive.joint("G") - foot, axis=-1))
    assert dev <= 0.5 and naive_dev > 5.0  # the others adapted: far better than C alone
    assert res.largest_move[1] > 1.0 and res.moves["O"] == 0.0 and res.moves["B"] == 0.0
    assert res.after.term("move[1] C").met


def test_a_drag_the_linkage_cannot_follow_stops_short(leg):
    # C 40 mm out to the left with nothing else allowed to move: the leg locks on the way
    res = edit(leg, {"move": [{"joint": "C", "to": [-64.0, 31.0]}], "limits": {"free": []}})
    assert not res.met and res.at_margin
    assert "only" in res.message and "of the way" in res.message
    c = res.linkage.initial[leg.joint_index("C")]
    frac = (c[0] - leg.initial[leg.joint_index("C"), 0]) / -40.0
    assert 0.0 < frac < 1.0
    assert linkfab.simulate(res.linkage).complete


def test_summary_reports_before_and_after(leg):
    res = edit(leg, read_spec(FIX / "edit-shrink.toml"))
    text = res.summary()
    for w in (
        "all goals met",
        "preserve[1] G",
        "enclosure",
        "margin min 1-|t|",
        "box (all joints)",
        "box G",
        "largest joint move",
        "Jacobians",
    ):
        assert w in text, text
    d = res.to_dict()
    assert d["met"] is True and d["after"]["margin"] == pytest.approx(res.after.margin)
    import json

    json.dumps(d, allow_nan=False)


# -- convergence: the Jansen leg recovered from perturbed lengths ---------------------------

# the 11 link lengths of the Jansen leg (m, j, k, b, c, d, e, f, g, h, i), and the order its
# joints are assembled in: (joint, from, from), each by the intersection of two circles
JANSEN_LINKS = (
    ("O", "A"), ("A", "C"), ("A", "D"), ("B", "C"), ("B", "D"), ("B", "E"),
    ("C", "E"), ("E", "F"), ("F", "D"), ("F", "G"), ("D", "G"),
)  # fmt: skip
JANSEN_ASSEMBLY = (
    ("C", "A", "B"),
    ("D", "A", "B"),
    ("E", "B", "C"),
    ("F", "E", "D"),
    ("G", "F", "D"),
)
RECOVERY_SEEDS = (0, 1, 6, 8, 12)  # the first five seeds whose leg assembles and completes


def jansen_perturbed(leg, seed: int, spread: float = 0.05):
    """The Jansen leg `leg` with each of its 11 link lengths (JANSEN_LINKS) scaled by a
    factor drawn uniformly from [1 - spread, 1 + spread], and the frame pivot B = (-a, -l)
    moved by scaling a and l by two more such factors (np.random.default_rng(seed), in
    that order). The crank axle O stays at (0, 0) and the crank along +x (A = (m, 0)); C,
    D, E, F, G are placed in turn by the intersection of the circles of their two links'
    new lengths about two placed joints, on the side the original leg has them. So x̄
    changes, the lengths change by up to ±spread, and the original leg is an exact solution
    (with B free). None when the new lengths do not assemble or the cycle locks up."""
    rng = np.random.default_rng(seed)
    f = rng.uniform(1.0 - spread, 1.0 + spread, len(JANSEN_LINKS) + 2)
    x0 = {n: leg.initial[leg.joint_index(n)] for n in leg.joint_names}
    length = {
        frozenset(ab): f[c] * float(np.linalg.norm(x0[ab[0]] - x0[ab[1]]))
        for c, ab in enumerate(JANSEN_LINKS)
    }
    x = {"O": x0["O"], "B": x0["B"] * f[-2:], "A": np.array([length[frozenset("OA")], 0.0])}
    for k, i, j in JANSEN_ASSEMBLY:
        d = x[j] - x[i]
        u, v = x0[j] - x0[i], x0[k] - x0[i]
        side = np.sign(u[0] * v[1] - u[1] * v[0])
        l, ri, rj = np.linalg.norm(d), length[frozenset((i, k))], length[frozenset((j, k))]
        a = (ri * ri - rj * rj + l * l) / (2.0 * l)
        if ri * ri <= a * a:
            return None
        e = d / l
        x[k] = x[i] + a * e + side * np.sqrt(ri * ri - a * a) * np.array([-e[1], e[0]])
    lk = leg.replace(initial=np.array([x[n] for n in leg.joint_names]))
    return lk if linkfab.simulate(lk, strict=False).complete else None


def _recover(foot, free=None) -> dict:
    spec = {"target": [{"joint": "G", "points": foot.tolist(), "samples": list(range(len(foot)))}]}
    return spec if free is None else {**spec, "limits": {"free": list(free)}}


@pytest.mark.parametrize("seed", RECOVERY_SEEDS)
def test_recovers_the_jansen_leg_from_perturbed_lengths(leg, foot, seed):
    """From the leg with its lengths and frame pivot perturbed by a seeded ±5 %
    (`jansen_perturbed`), the foot G is brought back onto the holy-numbers path within
    0.01 mm (mean and largest distance) when the frame pivot B may move."""
    start = jansen_perturbed(leg, seed)
    assert start is not None
    g0 = linkfab.simulate(start).joint("G")
    assert np.mean(np.linalg.norm(g0 - foot, axis=-1)) > 2.0
    res = edit(start, _recover(foot, free="ABCDEFG"))
    assert res.met, res.message
    g = linkfab.simulate(linkfab.loads(res.to_toml())).joint("G")  # the file, independently
    dist = np.linalg.norm(g - foot, axis=-1)
    assert np.mean(dist) <= 0.01 and np.max(dist) <= 0.01
    # fewer simulates than scipy's least squares with forward differences needs for the
    # same recovery (46–90 over pylinkage's 13 parameters, 64–351 over these 14)
    assert res.iterations <= 13 and res.evaluations <= 13


def test_recovery_with_the_frame_pivot_fixed_names_what_stopped_it(leg, foot):
    # by default B (on the fixed frame) may not move: no exact solution over the other
    # joints; the editor ends at a minimum over them and says so, naming O and B
    start = jansen_perturbed(leg, RECOVERY_SEEDS[0])
    res = edit(start, _recover(foot))
    assert not res.met
    assert dict(res.stopped_by) == {"target[1] G": "free joints"}
    assert "target[1] G is at a minimum over the free joints A, C, D, E, F, G" in res.message
    assert "it depends on O, B, which may not move (list them in [limits] free)" in res.message
    assert res.to_dict()["stopped_by"] == {"target[1] G": "free joints"}


def test_what_stopped_it_names_conflicting_goals_and_the_budget(leg, foot):
    start = jansen_perturbed(leg, RECOVERY_SEEDS[0])
    tight = {"joint": "E", "tolerance": 0.01}  # E must stay, but G's path needs E to move
    res = edit(start, {**_recover(foot, free="ABCDEFG"), "preserve": [tight]})
    assert not res.met
    assert res.stopped_by["target[1] G"] == "preserve[1] E"
    assert "target[1] G is held back by preserve[1] E" in res.message
    res = edit(
        start, {**_recover(foot, free="ABCDEFG"), "solver": {"max_evaluations": 3, "rounds": 1}}
    )
    assert dict(res.stopped_by) == {"target[1] G": "max_evaluations"}
    assert "used all its 3 evaluations ([solver] max_evaluations)" in res.message


# -- the edited design file --------------------------------------------------------------

_DRAG = {
    "move": [{"joint": "C", "to": [-23.0, 32.0]}],
    "preserve": [{"joint": "G", "tolerance": 5.0}],
}


def _commented_leg(path: Path) -> Path:
    """The Jansen leg (60 samples) with an inline comment on the dragged joint C, a foot
    G written over three lines with comments, and a comment in the middle of the file."""
    text = JANSEN.read_text(encoding="utf-8").replace("samples = 360", "samples = 60")
    for old, new in (
        ("C = [-24.013535, 31.272097]", "C = [-24.013535, 31.272097]  # upper pivot (dragged)"),
        (
            "G = [-43.160111, -91.756933]",
            "G = [\n  -43.160111,  # foot x\n  -91.756933,  # foot y\n]",
        ),
        ("[components.ground]", "# -- the frame: O and B never move --\n[components.ground]"),
    ):
        assert old in text
        text = text.replace(old, new)
    path.write_text(text, encoding="utf-8")
    return path


def _is_joint_line(line: str) -> bool:
    return bool(re.match(r"^\s*([A-Za-z0-9_-]+ = \[|-?[0-9.]+,)", line))


def test_edited_file_keeps_every_comment_and_the_layout(tmp_path, capsys):
    d = _commented_leg(tmp_path / "leg.toml")
    s = tmp_path / "drag.toml"
    s.write_text(
        '[[move]]\njoint = "C"\nto = [-23.0, 32.0]\n[[preserve]]\njoint = "G"\ntolerance = 5.0\n'
    )
    res = edit(linkfab.load(d), read_spec(s))
    assert res.met, res.message
    out = tmp_path / "new.toml"
    assert main(["edit", str(d), "--spec", str(s), "-o", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert text == res.to_toml()
    lines, orig = text.splitlines(), d.read_text(encoding="utf-8").splitlines()
    assert lines[0] == f"# Edited by linkfab edit from {d}: all goals met" and lines[1] == "#"
    assert "C = [-23.000000, 32.000000]  # upper pivot (dragged)" in lines
    for comment in ("  # foot x", "  # foot y", "# -- the frame: O and B never move --"):
        assert sum(comment in line for line in lines) == 1, comment
    # line for line the original, but for the coordinates of the joints that moved
    assert len(lines) == len(orig) + 2
    changed = [(a, b) for a, b in zip(orig, lines[2:]) if a != b]
    assert changed and all(_is_joint_line(a) and _is_joint_line(b) for a, b in changed)
    new = linkfab.load(out)
    assert new == res.linkage and np.array_equal(new.initial, res.linkage.initial)


def test_edited_file_without_a_readable_source(tmp_path):
    # a design parsed from text has no file: written afresh, under the note
    lk = linkfab.loads(JANSEN.read_text(encoding="utf-8").replace("samples = 360", "samples = 60"))
    res = edit(lk, _DRAG)
    text = res.to_toml()
    assert text.startswith("# Edited by linkfab edit from <string>: all goals met\n")
    assert linkfab.loads(text) == res.linkage
    # a file that changed after it was read no longer describes the design: afresh too
    d = _commented_leg(tmp_path / "leg.toml")
    res = edit(linkfab.load(d), _DRAG)
    d.write_text(d.read_text(encoding="utf-8").replace("holy numbers", "renamed"), encoding="utf-8")
    text = res.to_toml()
    assert linkfab.loads(text) == res.linkage and "# foot x" not in text


# -- the command -------------------------------------------------------------------------


def test_cli_edit_writes_design_and_plot(tmp_path, capsys):
    out, png = tmp_path / "new.toml", tmp_path / "edit.png"
    rc = main(
        [
            "edit",
            str(JANSEN),
            "--spec",
            str(FIX / "edit-shrink.toml"),
            "-o",
            str(out),
            "--plot",
            str(png),
        ]
    )
    assert rc == 0
    assert "all goals met" in capsys.readouterr().out
    new = linkfab.load(out)
    m0, m1 = linkfab.simulate(linkfab.load(JANSEN)), linkfab.simulate(new)
    assert _box_area(m1) <= 0.85 * _box_area(m0) * (1 + 1e-4)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_edit_stopped_short_exits_1_and_still_writes(tmp_path, capsys):
    out = tmp_path / "new.toml"
    rc = main(["edit", str(JANSEN), "--spec", str(FIX / "edit-lock.toml"), "-o", str(out)])
    assert rc == 1
    assert "stopped at the margin" in capsys.readouterr().out
    assert linkfab.simulate(linkfab.load(out)).complete


def test_cli_edit_bad_spec_exits_2(tmp_path, capsys):
    out = tmp_path / "new.toml"
    rc = main(["edit", str(JANSEN), "--spec", str(FIX / "edit-bad-key.toml"), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "linkfab: error:" in err and "unknown key 'point'" in err and "Traceback" not in err
    assert not out.exists()
    rc = main(["edit", str(JANSEN), "--spec", str(tmp_path / "missing.toml"), "-o", str(out)])
    assert rc == 2 and "no such edit file" in capsys.readouterr().err


def test_cli_edit_locking_design_exits_1(tmp_path, capsys):
    rc = main(
        [
            "edit",
            str(FIX / "fourbar-lockup.toml"),
            "--spec",
            str(FIX / "edit-shrink.toml"),
            "-o",
            str(tmp_path / "x.toml"),
        ]
    )
    assert rc == 1
    assert "locks up" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()
