"""Motion: trajectories against an independent solver, lock-up, batches, and the exact
state derivatives against central finite differences."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from reference import reference_motion
from test_design import FOURBAR

import linkfab
from linkfab import LockupError

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = sorted((ROOT / "designs").glob("*.toml"))
FIX = ROOT / "tests" / "fixtures"


def fixture(name: str) -> Path:
    p = FIX / name
    assert p.exists(), f"fixture {name} missing"
    return p


# Designs checked against the Newton reference: every bundled one (plates, a collinear
# plate in chebyshev/hoekens, several legs on one crank) plus fixtures with two motors
# (speed, phase) and a cw non-uniform profile.
REFERENCE_CASES = DESIGNS + [FIX / "fivebar-two-motors.toml", FIX / "fourbar-cw-angles.toml"]


@pytest.mark.parametrize("path", REFERENCE_CASES, ids=lambda p: p.stem)
def test_trajectory_matches_independent_solver(path):
    assert path.exists(), path
    lk = linkfab.load(path)
    n = min(lk.motion.samples, 120) if lk.motion.angles is None else None
    m = linkfab.simulate(lk, samples=n)
    names, ref = reference_motion(path, np.degrees(m.angles))
    assert tuple(names) == m.joint_names
    scale = max(1.0, float(np.abs(lk.initial).max()))
    np.testing.assert_allclose(m.positions, ref, atol=1e-6 * scale, rtol=0)


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.stem)
def test_sample_zero_reproduces_initial(path):
    lk = linkfab.load(path)
    m = linkfab.simulate(lk)
    assert m.positions.shape == (lk.motion.samples, len(lk.joint_names), 2)
    if all(mo.phase == 0 for mo in lk.motors) and m.angles[0] == 0:
        np.testing.assert_allclose(m.positions[0], lk.initial, atol=1e-10 * np.abs(lk.initial).max())
    assert m.complete and np.all(m.margin > 0)
    assert np.all(m.margin <= 1)


def test_rigid_body_lengths_preserved_everywhere():
    for path in DESIGNS:
        lk = linkfab.load(path)
        m = linkfab.simulate(lk)
        for c in lk.components.values():
            idx = [lk.joint_index(j) for j in c.joints]
            p = m.positions[:, idx]
            d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
            d0 = np.linalg.norm(lk.initial[idx][:, None] - lk.initial[idx][None], axis=-1)
            np.testing.assert_allclose(d, np.broadcast_to(d0, d.shape), atol=1e-8, err_msg=f"{path.stem}:{c.name}")


def _fourbar(crank: float, coupler: float, rocker: float, ground: float, theta0=0.0):
    """A crank-rocker O-A-B-Q in text form; returns (text, B position)."""
    A = np.array([crank * np.cos(theta0), crank * np.sin(theta0)])
    Q = np.array([ground, 0.0])
    d = np.linalg.norm(Q - A)
    a = (coupler**2 - rocker**2 + d**2) / (2 * d)
    h = np.sqrt(coupler**2 - a**2)
    e = (Q - A) / d
    B = A + a * e + h * np.array([-e[1], e[0]])
    text = f"""format = 1
name = "fb"
[joints]
O = [0.0, 0.0]
A = [{float(A[0])!r}, {float(A[1])!r}]
B = [{float(B[0])!r}, {float(B[1])!r}]
Q = [{float(ground)!r}, 0.0]
[components.ground]
joints = ["O", "Q"]
fixed = true
[components.crank]
joints = ["O", "A"]
[components.coupler]
joints = ["A", "B"]
[components.rocker]
joints = ["Q", "B"]
[[motors]]
joint = "O"
drives = "crank"
"""
    return text


def test_fourbar_closed_form():
    lk = linkfab.loads(_fourbar(10, 35, 25, 30))
    m = linkfab.simulate(lk, samples=72)
    th = 2 * np.pi * np.arange(72) / 72
    A = 10 * np.stack([np.cos(th), np.sin(th)], -1)
    np.testing.assert_allclose(m.joint("A"), A, atol=1e-12)
    # B: intersection of circle(A, 35) and circle(Q, 25), on the upper branch
    Q = np.array([30.0, 0.0])
    d = np.linalg.norm(Q - A, axis=-1)
    a = (35**2 - 25**2 + d**2) / (2 * d)
    h = np.sqrt(35**2 - a**2)
    e = (Q - A) / d[:, None]
    B = A + a[:, None] * e + h[:, None] * np.stack([-e[:, 1], e[:, 0]], -1)
    np.testing.assert_allclose(m.joint("B"), B, atol=1e-10)
    # margin = 1 - |cos| of the angle at A between AQ and AB
    np.testing.assert_allclose(m.margin, 1 - np.abs(a / 35), atol=1e-12)


def test_lockup_names_sample_and_joint():
    # not Grashof: crank 20 too long for coupler 25 / rocker 20 over ground 30
    lk = linkfab.loads(_fourbar(20, 25, 20, 30))
    n = 360
    th = 2 * np.pi * np.arange(n) / n
    A = 20 * np.stack([np.cos(th), np.sin(th)], -1)
    d = np.linalg.norm(np.array([30.0, 0.0]) - A, axis=-1)
    fails = (d > 45) | (d < 5)
    first = int(np.argmax(fails))
    assert fails.any() and first > 0
    with pytest.raises(LockupError) as e:
        linkfab.simulate(lk, samples=n)
    assert e.value.sample == first and e.value.joint == "B"
    assert e.value.angle == pytest.approx(th[first])
    assert f"sample {first}" in str(e.value) and "'B'" in str(e.value)
    m = linkfab.simulate(lk, samples=n, strict=False)
    np.testing.assert_array_equal(m.valid, ~fails)
    assert not m.complete
    bad = ~m.valid
    assert np.all(np.isnan(m.joint("B")[bad])) and np.all(np.isfinite(m.joint("B")[~bad]))
    assert np.all(np.isfinite(m.joint("A"))) and np.all(np.isfinite(m.joint("Q")))
    assert np.all(np.isnan(m.margin[bad]))
    assert np.all(np.isnan(m.triangle_margins[bad]))
    (step,) = linkfab.plan(lk).triangles
    i, j = (lk.joint_names[q] for q in step.sources)
    a, b = (np.linalg.norm(lk.initial[lk.joint_index(q)] - lk.initial[lk.joint_index("B")])
            for q in (i, j))
    l = np.linalg.norm(m.joint(j) - m.joint(i), axis=-1)
    t = (l**2 + a**2 - b**2) / (2 * l * a)
    np.testing.assert_allclose(m.triangle_margins[~bad, 0], 1 - np.abs(t[~bad]), atol=1e-12)
    np.testing.assert_allclose(m.margin[~bad], m.triangle_margins[~bad].min(-1), atol=0)


def test_lockup_fixture():
    path = fixture("fourbar-lockup.toml")
    lk = linkfab.load(path)
    m = linkfab.simulate(lk, strict=False)
    assert not m.complete
    with pytest.raises(LockupError) as e:
        linkfab.simulate(lk)
    assert e.value.sample == int(np.argmin(m.valid)) == 136  # crank 136°, worked by hand
    assert e.value.joint == "C"
    i = e.value.sample
    assert np.isnan(m.positions[i, lk.joint_index(e.value.joint)]).all()


def test_cw_profile_and_speed_phase():
    text = _fourbar(10, 35, 25, 30).replace('drives = "crank"', 'drives = "crank"\ndirection = "cw"\nspeed = 2.0\nphase = 30.0')
    lk = linkfab.loads(text)
    angles = np.radians([0.0, 5.0, 7.5, 40.0, 41.0, 100.0, 300.0])
    m = linkfab.simulate(lk, angles=angles)
    th = -(2.0 * angles + np.radians(30.0))
    x0 = lk.initial[lk.joint_index("A")]
    R = np.stack([np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], -2)
    np.testing.assert_allclose(m.joint("A"), R @ x0, atol=1e-12)
    np.testing.assert_allclose(m.angles, angles)


def test_samples_and_profile_from_file():
    text = _fourbar(10, 35, 25, 30) + "[motion]\nangles = [0, 90, 180, 270]\n"
    lk = linkfab.loads(text)
    m = linkfab.simulate(lk)
    np.testing.assert_allclose(np.degrees(m.angles), [0, 90, 180, 270])
    np.testing.assert_allclose(m.joint("A")[1], [0, 10], atol=1e-12)
    m = linkfab.simulate(lk, samples=8)
    assert m.samples == 8


def test_uniform_profile_large_n_accurate():
    lk = linkfab.loads(_fourbar(10, 35, 25, 30))
    m = linkfab.simulate(lk, samples=50_000)
    th = m.angles
    np.testing.assert_allclose(m.joint("A"), 10 * np.stack([np.cos(th), np.sin(th)], -1), atol=1e-12)


def test_batch_matches_single():
    lk = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    rng = np.random.default_rng(1)
    X = lk.initial + rng.normal(0, 0.05, (2, 3) + lk.initial.shape)
    mb = linkfab.simulate(lk, initial=X, samples=90, derivatives=True)
    assert mb.positions.shape == (2, 3, 90, 8, 2)
    assert mb.jacobian.shape == (2, 3, 90, 8, 2, 8, 2)
    assert mb.valid.shape == mb.margin.shape == mb.angles.shape == (2, 3, 90)
    for a in range(2):
        for b in range(3):
            m = linkfab.simulate(lk, initial=X[a, b], samples=90, derivatives=True)
            np.testing.assert_allclose(mb.positions[a, b], m.positions, atol=1e-12)
            np.testing.assert_allclose(mb.jacobian[a, b], m.jacobian, atol=1e-9)
            np.testing.assert_allclose(mb.margin[a, b], m.margin, atol=1e-12)


def test_batch_matches_single_across_blocks():
    # n = 5000: the uniform profile comes from the √n tables (scaled per design), and the
    # Jacobian is evaluated in two sample blocks
    lk = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    X = lk.initial + np.random.default_rng(2).normal(0, 0.05, (2,) + lk.initial.shape)
    mb = linkfab.simulate(lk, initial=X, samples=5000, derivatives=True)
    for b in range(2):
        m = linkfab.simulate(lk, initial=X[b], samples=5000, derivatives=True)
        np.testing.assert_allclose(mb.positions[b], m.positions, atol=1e-12)
        np.testing.assert_allclose(mb.jacobian[b], m.jacobian, atol=1e-9)
        np.testing.assert_allclose(mb.triangle_margins[b], m.triangle_margins, atol=1e-12)
    # the crank joint against its closed form, for both designs
    th = 2 * np.pi * np.arange(5000) / 5000
    for b in range(2):
        r = X[b, lk.joint_index("A")] - X[b, lk.joint_index("O")]
        ref = np.stack([r[0] * np.cos(th) - r[1] * np.sin(th),
                        r[0] * np.sin(th) + r[1] * np.cos(th)], -1) + X[b, lk.joint_index("O")]
        np.testing.assert_allclose(mb.joint("A")[b], ref, atol=1e-11)


def test_batch_lockup_names_batch_index():
    lk = linkfab.loads(_fourbar(10, 35, 25, 30))
    X = np.stack([lk.initial, lk.initial])
    X[1, 1] *= 2.5  # crank 25: the coupler can no longer reach
    m = linkfab.simulate(lk, initial=X, samples=36, strict=False)
    assert m.valid[0].all() and not m.valid[1].all()
    with pytest.raises(LockupError, match="batch index 1"):
        linkfab.simulate(lk, initial=X, samples=36)


def _fd_jacobian(lk, n, eps=1e-6):
    x0 = lk.initial
    J = len(x0)
    steps = []
    for m in range(J):
        for c in range(2):
            for s in (+1, -1):
                x = x0.copy()
                x[m, c] += s * eps
                steps.append(x)
    pos = linkfab.simulate(lk, samples=n, initial=np.array(steps)).positions  # (4J, n, J, 2)
    pos = pos.reshape(J, 2, 2, pos.shape[-3], J, 2)
    fd = (pos[:, :, 0] - pos[:, :, 1]) / (2 * eps)  # (J, 2, n, J, 2)
    return np.moveaxis(fd, (0, 1), (3, 4))  # (n, J, 2, J, 2)


@pytest.mark.parametrize("path", DESIGNS + [FIX / "fivebar-two-motors.toml"], ids=lambda p: p.stem)
def test_jacobian_matches_finite_differences(path):
    assert path.exists(), path
    lk = linkfab.load(path)
    n = 60 if lk.motion.angles is None else None
    m = linkfab.simulate(lk, samples=n, derivatives=True)
    fd = _fd_jacobian(lk, n)
    scale = np.abs(m.jacobian).max()
    err = np.abs(fd - m.jacobian).max() / scale
    assert err <= 1e-6, err
    # the jacobian is not trivially zero or identity away from sample 0
    assert np.abs(m.jacobian[1:] - m.jacobian[:1]).max() > 1e-3


def test_jacobian_identity_at_sample_zero():
    lk = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    m = linkfab.simulate(lk, derivatives=True)
    J = len(lk.joint_names)
    np.testing.assert_allclose(m.jacobian[0].reshape(2 * J, 2 * J), np.eye(2 * J), atol=1e-10)


def test_collinear_plate_has_no_nan_and_no_margin():
    text = FOURBAR.replace("P = [25.0, 40.0]", "P = [50.0, 50.0]")  # P on the line A-B
    lk = linkfab.loads(text)
    st = {lk.joint_names[s.joint]: s for s in linkfab.plan(lk).steps}
    assert st["P"].rule == "triangle" and st["P"].rigid
    m = linkfab.simulate(lk, derivatives=True)
    assert np.all(np.isfinite(m.positions)) and np.all(np.isfinite(m.jacobian))
    A, B, P = m.joint("A"), m.joint("B"), m.joint("P")
    np.testing.assert_allclose(P, A + 2 * (B - A), atol=1e-9)  # stays on the line, twice as far
    assert m.triangle_joints == ("B",)
    fd = _fd_jacobian(lk, 360)
    assert np.abs(fd - m.jacobian).max() / np.abs(m.jacobian).max() < 1e-6


def test_plan_rules():
    lk = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    pl = linkfab.plan(lk)
    assert pl is linkfab.plan(lk)  # computed once
    rules = {lk.joint_names[s.joint]: (s.rule, s.rigid) for s in pl.steps}
    assert rules["O"] == ("fixed", False) and rules["B"] == ("fixed", False)
    assert rules["A"] == ("motor", False)
    assert sorted(j for j, r in rules.items() if r == ("triangle", False)) == ["C", "D", "F"]
    assert sorted(j for j, r in rules.items() if r == ("triangle", True)) == ["E", "G"]
    placed: set[int] = set()
    for s in pl.steps:  # sources are always placed before
        assert set(s.sources) <= placed or s.rule == "fixed"
        placed.add(s.joint)
    assert placed == set(range(len(lk.joint_names)))
    for s in pl.triangles:  # λ is the orientation in x̄
        i, j = s.sources
        d, e = lk.initial[j] - lk.initial[i], lk.initial[s.joint] - lk.initial[i]
        assert s.sign == np.sign(d[0] * e[1] - d[1] * e[0])


DOUBLE = """format = 1
name = "double parallelogram"
[joints]
O = [0.0, 0.0]
A = [0.0, 10.0]
Q = [30.0, 0.0]
B = [30.0, 10.0]
M = [%s, 0.0]
N = [15.0, 10.0]
[components.ground]
joints = ["O", "Q", "M"]
fixed = true
[components.crank]
joints = ["O", "A"]
[components.rocker]
joints = ["Q", "B"]
[components.coupler]
joints = ["A", "N", "B"]
[components.middle]
joints = ["M", "N"]
[[motors]]
joint = "O"
drives = "crank"
"""


def test_overconstrained_redundant_bar():
    # M sits 1 mm off: the middle bar is not parallel to the crank, its length would have
    # to change as the coupler translates -> refused, naming the component and sample.
    lk = linkfab.loads(DOUBLE % "14.0")
    assert [(c, lk.joint_names[a], lk.joint_names[b]) for c, a, b in linkfab.plan(lk).redundant] == [
        ("middle", "M", "N")]
    with pytest.raises(linkfab.DesignError, match="component 'middle' is over-constrained.*sample 1"):
        linkfab.simulate(lk, samples=36)
    m = linkfab.simulate(lk, samples=36, strict=False)
    assert m.valid[0] and not m.valid[1:].any()


def test_consistent_redundant_bar_passes():
    # the double parallelogram, rocking ±60° (clear of its change point at ±90°, where
    # a parallelogram may fold into an anti-parallelogram): redundant but consistent
    lk = linkfab.loads(DOUBLE % "15.0")
    assert linkfab.plan(lk).redundant
    m = linkfab.simulate(lk, angles=np.radians(np.linspace(-60, 60, 25)))
    assert m.complete
    np.testing.assert_allclose(m.joint("N") - m.joint("A"), [[15.0, 0.0]] * 25, atol=1e-9)


def test_plan_describe():
    pl = linkfab.plan(linkfab.load(ROOT / "designs" / "jansen-leg.toml"))
    assert pl.describe() == ["O fixed", "B fixed", "A motor(O)", "C triangle(A,B)",
                             "E rigid(B,C)", "D triangle(A,B)", "F triangle(E,D)", "G rigid(F,D)"]
    assert pl.describe(detail=True)[3] == "C triangle(A,B) via j, upper λ=-1"


def test_samples_and_angles_must_agree():
    lk = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    with pytest.raises(linkfab.DesignError, match="samples = 10 but angles has 2"):
        linkfab.simulate(lk, samples=10, angles=[0.0, 1.0])
    assert linkfab.simulate(lk, samples=2, angles=[0.0, 1.0]).samples == 2
