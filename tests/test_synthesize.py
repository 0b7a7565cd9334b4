"""linkfab synthesize: screening then the editor's refinement, and the adaptive search
(evolution, minimax), on small versions of the bundled 11-point four-bar problem; the
minimax distances and their derivatives; the bundled specs read and bind; bad input
exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.synthesis.objectives import point_distance
from linkfab.synthesis.spec import bind, read_sweep, sweep_from_dict
from linkfab.synthesis.synthesize import synthesize

ROOT = Path(__file__).resolve().parents[1]
START = ROOT / "designs" / "fourbar-11pt-start.toml"
SPEC = ROOT / "designs" / "specs" / "fourbar-11pt.toml"


def _small(tmp_path: Path, count: int = 3000, best: int = 3, population: int = 0,
           generations: int = 0, minimax: bool = False) -> Path:
    """The bundled spec with fewer variants (at the design's 360 samples) and starts;
    without the evolution and the minimax unless asked."""
    text = SPEC.read_text()
    for old, new in (("count = 20000", f"count = {count}"), ("best = 8", f"best = {best}"),
                     ("chunk = 4096", "chunk = 1024"), ("population = 384",
                     f"population = {population}"), ("generations = 40",
                     f"generations = {generations}"), ("minimax = true",
                     f"minimax = {str(minimax).lower()}")):
        assert old in text
        text = text.replace(old, new)
    text = "\n".join(t for t in text.splitlines() if not t.startswith("samples = "))
    p = tmp_path / "small.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(("design", "spec"), [
    ("fourbar-11pt-start.toml", "fourbar-11pt.toml"),
    ("jansen-leg.toml", "jansen-stride.toml"),
    ("jansen-leg.toml", "jansen-sweep.toml"),
])
def test_bundled_specs_read_and_bind(design, spec):
    lk = linkfab.load(ROOT / "designs" / design)
    s = read_sweep(ROOT / "designs" / "specs" / spec, synthesis=spec != "jansen-sweep.toml")
    assert bind(s, lk).total == s.count


def test_refinement_improves_on_the_screening(tmp_path):
    lk = linkfab.load(START)
    spec = read_sweep(_small(tmp_path), synthesis=True)
    res = synthesize(lk, spec, progress=False)
    pts = np.array(spec.edit.targets[0].points)
    screened = [c for c in res.candidates if c.origin == "screened"]
    refined = [c for c in res.candidates if c.origin == "refined"]
    assert len(screened) == 3 and len(refined) == 3
    assert res.screened.evaluated == 3000 and res.screened.kept > 0
    best_screened = min(c.target_errors[0] for c in screened)
    assert best_screened > 10.0  # 3000 random four-bars: none within 10 mm of every point
    assert res.best.origin == "refined" and res.best.target_errors[0] < 0.5 * best_screened
    new = linkfab.loads(res.best.text, source=str(START))
    m = linkfab.simulate(new)
    err = point_distance(m.joint("P")[None], pts, "max")[0]
    assert err == pytest.approx(res.best.target_errors[0], abs=1e-9)
    assert float(np.min(m.margin)) >= 0.01 and res.best.feasible
    o, b = new.initial[new.joint_index("O")], new.initial[new.joint_index("B")]
    assert np.all(np.abs(o - [-70, -70]) <= 10.01) and np.all(np.abs(b - [70, -70]) <= 10.01)
    assert set(res.times) == {"screen", "refine", "choose"}
    assert sum(c.evaluations for c in refined) > 0


def test_cli_writes_the_design_and_the_report(tmp_path, capsys):
    out, rep = tmp_path / "new.toml", tmp_path / "rep.json"
    rc = main(["synthesize", str(START), "--spec", str(_small(tmp_path, 1500, 1)),
               "-o", str(out), "--report", str(rep), "--jobs", "1"])
    text = capsys.readouterr().out
    data = json.loads(rep.read_text())
    assert rc in (0, 1) and out.exists()
    assert "target P error" in text and "margin min 1-|t|" in text and "time: screen" in text
    assert data["evaluated"] == 1500 and data["best"]["target_errors"][0] > 0
    lk = linkfab.load(out)
    assert linkfab.simulate(lk).complete
    assert (rc == 0) == (data["best"]["target_errors"][0] <= 3.0)


def test_a_synthesis_needs_goals_to_refine(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[vary]]\njoint = 'A'\nx = [-40.0, -20.0]\n[[objective]]\nkind = 'margin'\n")
    out = tmp_path / "n.toml"
    assert main(["synthesize", str(START), "--spec", str(bad), "-o", str(out), "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs goals for its refinement" in err
    assert not out.exists()
    with pytest.raises(linkfab.DesignError, match="no place in a synthesis"):
        sweep_from_dict({"vary": [{"joint": "A", "x": [0, 1]}], "move": [{"joint": "A",
                         "to": [0, 0]}], "target": [{"joint": "P", "points": [[0, 0]]}]},
                        synthesis=True)


def test_evolution_and_minimax_improve_on_the_screening(tmp_path):
    lk = linkfab.load(START)
    spec = read_sweep(_small(tmp_path, 3000, 3, 64, 8, True), synthesis=True)
    assert (spec.refine_population, spec.refine_generations, spec.refine_minimax) == (64, 8, True)
    res = synthesize(lk, spec, progress=False)
    assert set(res.times) == {"screen", "evolve", "polish", "refine", "choose"}
    assert res.counts["evolved"] == 64 * 8 and res.counts["evolve_calls"] == 8
    assert res.counts["polished"] == 3 * 16 and res.counts["polish_jacobians"] > 0
    pts = np.array(spec.edit.targets[0].points)
    screened_best = float(res.screened.score[0])  # the screening's best, its largest distance
    starts = {c.variant: c for c in res.candidates if c.origin != "refined"}
    refined = {c.variant: c for c in res.candidates if c.origin == "refined"}
    assert len(starts) == 3 and set(refined) == set(starts)  # the 3 best after the minimax
    for v, c in refined.items():  # the minimax only ever improves a start
        assert c.target_errors[0] < starts[v].target_errors[0]
    assert res.best.origin == "refined"
    assert res.best.target_errors[0] < 0.5 * screened_best
    new = linkfab.loads(res.best.text, source=str(START))
    m = linkfab.simulate(new)
    err = point_distance(m.joint("P")[None], pts, "max")[0]
    assert err == pytest.approx(res.best.target_errors[0], abs=1e-9)
    assert float(np.min(m.margin)) >= 0.01
    o, b = new.initial[new.joint_index("O")], new.initial[new.joint_index("B")]
    assert np.all(np.abs(o - [-70, -70]) <= 10.0) and np.all(np.abs(b - [70, -70]) <= 10.0)
    assert "minimax" in res.best.text and "evolved" in res.summary()


def test_evolution_keeps_its_best_and_its_ranges():
    lk = linkfab.load(START)
    spec = read_sweep(SPEC, synthesis=True)
    bound = bind(spec, lk)
    from linkfab.synthesis.evolve import evolve
    from linkfab.synthesis.screen import screen, screen_values

    c = screen(bound, 0, 2048)
    order = np.argsort(np.where(c.kept, c.score, np.inf))[:32]
    ev = evolve(bound, c.values[order], c.score[order], 6, seed=3)
    assert ev.evaluated == 32 * 6 and ev.calls == 6
    assert ev.score[0] <= c.score[order][0] and np.all(np.diff(ev.score) >= 0)
    assert np.all(ev.values >= bound.lo) and np.all(ev.values <= bound.hi)
    again = screen_values(bound, ev.values[:4]).score  # the scores are the designs'
    np.testing.assert_allclose(again, ev.score[:4], rtol=0, atol=1e-12)
    ev2 = evolve(bound, c.values[order], c.score[order], 6, seed=3)
    np.testing.assert_array_equal(ev2.values, ev.values)  # seeded: the same population


def test_minimax_distances_and_their_derivatives():
    from linkfab.synthesis import minimax as mm

    lk = linkfab.load(START)
    spec = read_sweep(SPEC, synthesis=True)
    q = np.array(spec.edit.targets[0].points)
    P = lk.joint_index("P")
    cols = np.array([(lk.joint_index(j), a) for j in "OBACP" for a in (0, 1)])
    pb = mm.Problem(lk, ((P, q),), cols, np.full(10, -np.inf), np.full(10, np.inf), 0.01,
                    (5.0, 300.0))
    z = pb.variables(lk.initial[None])
    m = linkfab.simulate(lk)
    d = mm.distances(m.joint("P")[None], q)[0]  # the two segments at the closest sample
    full = point_distance(m.joint("P")[None], q, "max")[0]  # every segment
    assert d.max() == pytest.approx(full, abs=1e-12)
    d0, G, ok = mm.linearize(pb, z)
    assert ok[0]
    h = 1e-6
    zs = z + h * np.eye(10)
    dp = mm.all_distances(pb, linkfab.simulate(lk, initial=pb.designs(zs)).positions)
    zs = z - h * np.eye(10)
    dm = mm.all_distances(pb, linkfab.simulate(lk, initial=pb.designs(zs)).positions)
    np.testing.assert_allclose(G[0], ((dp - dm) / (2 * h)).T, atol=1e-5)
    z1, best, jac, calls = mm.refine(pb, z, stages=(4.0, 64.0), iterations=6)
    assert best[0] < 0.7 * full and jac >= 2 and calls >= 2  # 126 -> 76 mm in 12 steps
    assert mm.largest(pb, pb.designs(z1))[0] == pytest.approx(best[0], abs=1e-12)


@pytest.mark.parametrize(("refine", "words"), [
    ({"generations": 5}, "needs a population of at least 4"),
    ({"minimax": "yes"}, "minimax must be true or false"),
])
def test_bad_adaptive_settings_are_refused(refine, words):
    data = {"vary": [{"joint": "A", "x": [0, 1]}], "refine": refine,
            "target": [{"joint": "P", "points": [[0, 0]]}]}
    with pytest.raises(linkfab.DesignError, match=words):
        sweep_from_dict(data, synthesis=True)
    at = {"vary": [{"joint": "A", "x": [0, 1]}], "refine": {"minimax": True},
          "target": [{"joint": "P", "points": [[0, 0]], "samples": [0]}]}
    with pytest.raises(linkfab.DesignError, match="minimax needs a"):
        sweep_from_dict(at, synthesis=True)
