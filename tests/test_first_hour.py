"""Defects a new user met in the first hour: the layer count's proof in build's words and
report.json, stride only for a foot, a batch failure's long reason, edited coordinates."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.kinematics.summary import trace_stats

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "designs"
FIX = ROOT / "tests" / "fixtures"


@pytest.mark.xdist_group("bundled-layering")  # one worker computes the layerings once
def test_the_strandbeest_count_is_proven_for_its_bolt_directions(bundled_layering):
    """The one bundled design whose bolt directions are too many to try: every report
    says so in the same words (`Layering.proof`; report.json embeds `to_dict()`, the
    same as `layers --json`, and the build prints `proof`: both tested on the Jansen leg)."""
    lk, _, lay = bundled_layering(DESIGNS / "strandbeest-3leg.toml")
    d = lay.to_dict()
    assert d["count"] == 20
    assert (d["optimal"], d["directions_optimal"]) == (True, False)
    assert isinstance(d["span_optimal"], bool)
    assert d["proof"] == "proven minimal for these bolt directions"
    assert lay.summary().startswith(
        f"{lk.name}: 20 layers (proven minimal for these bolt directions)")


def test_jansen_build_words_are_proven_minimal(tmp_path, capsys):
    assert main(["build", str(DESIGNS / "jansen-leg.toml"), "-o", str(tmp_path / "j"),
                 "--no-check"]) == 0
    assert "5 layers (proven minimal);" in capsys.readouterr().out
    rep = json.loads((tmp_path / "j" / "report.json").read_text())
    lay = rep["layering"]
    assert (lay["optimal"], lay["directions_optimal"]) == (True, True)
    from importlib import metadata

    assert rep["versions"]["linkfab"] == linkfab.__version__
    for dist in ("build123d", "trimesh", "manifold3d", "numpy"):
        assert rep["versions"][dist] == metadata.version(dist)
    assert rep["versions"]["OCP"] != "not installed"


@pytest.mark.parametrize("design,joint,stride", [
    ("jansen-leg", "G", 58.75), ("peaucellier-lipkin", "P", None),
    ("hoekens-straight-line", "P", None), ("klann-walker", "P33", 61.71),
    ("chebyshev-lambda", "P", 93.20), ("watt-six-bar", "D", None),  # D rocks: no foot
])
def test_stride_only_for_a_trace_with_a_ground_phase(capsys, design, joint, stride):
    lk = linkfab.load(DESIGNS / f"{design}.toml")
    t = trace_stats(linkfab.simulate(lk, strict=False), joint)
    assert main(["simulate", str(DESIGNS / f"{design}.toml")]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if f"trace {joint}:" in x)
    if stride is None:
        assert t["stride"] is None and "stride" not in line
    else:
        assert t["stride"] == pytest.approx(stride, abs=0.01)
        assert f"stride {stride:.2f} mm (ground phase)" in line


def test_a_long_failure_reason_keeps_the_table_whole(tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(FIX / "build-fourbar.toml", d / "good.toml")
    long = "x" * 800
    (d / "bad.toml").write_text(f'format = 1\nname = "bad"\n{long} = 1\n')
    out = tmp_path / "out"
    rc = main(["build", str(d / "good.toml"), str(d / "bad.toml"), "-o", str(out), "--no-check"])
    cap = capsys.readouterr()
    assert rc == 1
    rows = [r for r in cap.out.splitlines() if r.startswith(("good.toml", "bad.toml"))]
    assert len(rows) == 2 and all(len(r) <= 140 for r in rows)
    assert long in cap.err  # the whole reason, after the table
    log = (out / "batch.log").read_text()
    assert long in log and "1 of 2 designs built" in log


def test_edited_designs_are_written_at_a_micrometre(tmp_path, capsys):
    out = tmp_path / "new.toml"
    rc = main(["edit", str(DESIGNS / "jansen-leg.toml"), "--spec",
               str(DESIGNS / "specs" / "jansen-lift.toml"), "-o", str(out)])
    assert rc == 0
    coords = re.findall(r"^\w+ = \[(-?[\d.]+), (-?[\d.]+)\]$", out.read_text(), flags=re.M)
    assert len(coords) == 8
    for x, y in coords:
        for v in (x, y):
            assert len(v.split(".")[1]) <= 6, v
    lk = linkfab.load(out)
    assert linkfab.simulate(lk).complete
