"""linkfab edit safety: -o never silently overwrites the design (--in-place, and then only
with an edit that met every goal); impossible specs are refused by their spec entry, not
blamed on the design; degenerate results (a part shorter than its pin holes) are never
"all goals met"."""

from __future__ import annotations

import argparse
import importlib
import itertools
import os
from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.cli.edit import cmd_edit
from linkfab.cli.main import main
from linkfab.editing.editor import EditProblem, edit, spec_from_dict
from linkfab.errors import EditError

E = importlib.import_module("linkfab.editing.editor")  # the module (linkfab.edit is the function)

ROOT = Path(__file__).resolve().parents[1]
JANSEN = ROOT / "designs" / "jansen-leg.toml"

# a drag the leg cannot follow with nothing else free: stops short (exit 1), quickly
FAILING = '[[move]]\njoint = "C"\nto = [-64.0, 31.0]\n[limits]\nfree = []\n'
# a small drag the rest of the leg follows: every goal met (exit 0)
MEETING = '[[move]]\njoint = "C"\nto = [-23.0, 32.0]\n[[preserve]]\njoint = "G"\ntolerance = 5.0\n'


def _design(tmp_path: Path, samples: int = 60, extra: str = "", name: str = "leg.toml") -> Path:
    """A copy of the Jansen leg (fewer samples: fast) in tmp_path."""
    text = JANSEN.read_text(encoding="utf-8")
    assert "samples = 360" in text
    p = tmp_path / name
    p.write_text(text.replace("samples = 360", f"samples = {samples}") + extra, encoding="utf-8")
    return p


def _spec(tmp_path: Path, text: str, name: str = "edits.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _args(design, spec, out, plot=None, in_place=False) -> argparse.Namespace:
    return argparse.Namespace(
        design=str(design), spec=str(spec), out=str(out), plot=plot, in_place=in_place
    )


def _part_lengths(lk) -> dict[tuple[str, str, str], float]:
    """Distance of every pair of joints of one component, independently of the editor."""
    out = {}
    for c in lk.components.values():
        for a, b in itertools.combinations(c.joints, 2):
            xa, xb = lk.initial[lk.joint_index(a)], lk.initial[lk.joint_index(b)]
            out[(c.name, a, b)] = float(np.hypot(*(xa - xb)))
    return out


# -- 1. -o equal to the design ----------------------------------------------------------


@pytest.mark.parametrize("spelling", ["same", "dotted", "symlink", "hardlink"])
def test_out_equal_to_the_design_is_refused_without_in_place(
    tmp_path, capsys, monkeypatch, spelling
):
    d = _design(tmp_path)
    _spec(tmp_path, FAILING)
    (tmp_path / "sub").mkdir()
    out = {
        "same": "leg.toml",
        "dotted": "sub/../leg.toml",
        "symlink": "link.toml",
        "hardlink": "hard.toml",
    }[spelling]
    if spelling == "symlink":
        os.symlink("leg.toml", tmp_path / "link.toml")
    if spelling == "hardlink":
        os.link(d, tmp_path / "hard.toml")
    before = d.read_bytes()
    monkeypatch.chdir(tmp_path)
    rc = main(["edit", "leg.toml", "--spec", "edits.toml", "-o", out])
    cap = capsys.readouterr()
    assert rc == 2
    assert cap.out == ""  # refused before any work
    lines = cap.err.splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0] == (
        f"linkfab: error: -o {out} is the design file leg.toml: give another -o, or "
        "--in-place to overwrite it (only with an edit that meets every goal)"
    )
    assert d.read_bytes() == before
    if spelling == "symlink":
        assert (tmp_path / "link.toml").is_symlink()
    if spelling == "hardlink":
        assert (tmp_path / "hard.toml").read_bytes() == before


def test_in_place_never_writes_a_failed_edit(tmp_path, capsys):
    d = _design(tmp_path)
    s = _spec(tmp_path, FAILING)
    before = d.read_bytes()
    rc = cmd_edit(_args(d, s, d, in_place=True))
    cap = capsys.readouterr()
    assert rc == 1
    assert "stopped short" in cap.out
    assert f"linkfab: {d} left unchanged: --in-place overwrites the design only" in cap.err
    assert d.read_bytes() == before
    # the same edit to another file is still written, and is a working design
    other = tmp_path / "partial.toml"
    assert cmd_edit(_args(d, s, other)) == 1
    lk = linkfab.load(other)
    assert linkfab.simulate(lk).complete
    assert not np.array_equal(lk.initial, linkfab.load(d).initial)


def test_in_place_writes_an_edit_that_meets_every_goal(tmp_path, capsys):
    d = _design(tmp_path)
    s = _spec(tmp_path, MEETING)
    before = d.read_bytes()
    rc = cmd_edit(_args(d, s, d, in_place=True))
    assert rc == 0
    assert "all goals met" in capsys.readouterr().out
    after = d.read_bytes()
    assert after != before
    assert after.startswith(b"# Edited by linkfab edit from ")
    lk = linkfab.load(d)
    assert tuple(lk.initial[lk.joint_index("C")]) == (-23.0, 32.0)
    assert linkfab.simulate(lk).complete


def test_out_equal_to_the_spec_or_plot_equal_to_an_input_is_refused(tmp_path, capsys):
    d = _design(tmp_path)
    s = _spec(tmp_path, MEETING)
    d0, s0 = d.read_bytes(), s.read_bytes()
    rc = main(["edit", str(d), "--spec", str(s), "-o", str(s), "--in-place"])
    assert rc == 2
    assert f"-o {s} is the edit file {s}" in capsys.readouterr().err
    png = tmp_path / "x.png"
    rc = main(["edit", str(d), "--spec", str(s), "-o", str(png), "--plot", str(png)])
    assert rc == 2
    assert f"--plot {png} is the -o file {png}" in capsys.readouterr().err
    assert d.read_bytes() == d0 and s.read_bytes() == s0 and not png.exists()


def test_an_impossible_spec_with_in_place_leaves_the_design(tmp_path):
    d = _design(tmp_path)
    s = _spec(tmp_path, '[[move]]\njoint = "A"\nto = [0.0, 0.0]\n')
    before = d.read_bytes()
    with pytest.raises(EditError, match="would put 'A' onto 'O'"):
        cmd_edit(_args(d, s, d, in_place=True))
    assert d.read_bytes() == before


# -- 2. impossible specs name the spec entry ---------------------------------------------


def test_a_tiny_shrink_names_the_spec_entry(tmp_path, capsys, monkeypatch):
    _design(tmp_path)
    _spec(tmp_path, "[enclosure]\nshrink = 1e-300\n")
    monkeypatch.chdir(tmp_path)
    rc = main(["edit", "leg.toml", "--spec", "edits.toml", "-o", "new.toml"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith(
        "linkfab: error: edits.toml: [enclosure] shrink = 1e-300: shrink must be in (0, 1]"
    )
    assert "at least 0.01" in err and "coincide" not in err and "leg.toml" not in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "new.toml").exists()
    # the bound itself is accepted, just below it is not
    assert spec_from_dict({"enclosure": {"shrink": 0.01}}).enclosure.shrink == 0.01
    with pytest.raises(EditError, match=r"\[enclosure\] shrink = 0.0099"):
        spec_from_dict({"enclosure": {"shrink": 0.0099}})


def test_a_move_onto_a_joint_of_its_component_names_the_move(tmp_path, capsys, monkeypatch):
    _design(tmp_path)
    _spec(tmp_path, '[[move]]\njoint = "A"\nto = [0.0, 0.0]\n')
    monkeypatch.chdir(tmp_path)
    rc = main(["edit", "leg.toml", "--spec", "edits.toml", "-o", "new.toml"])
    assert rc == 2
    assert capsys.readouterr().err == (
        "linkfab: error: edits.toml: [[move]] #1 (joint 'A' to [0, 0]): would put 'A' onto "
        "'O', which share component 'crank'\n"
    )
    assert not (tmp_path / "new.toml").exists()


def test_a_move_too_close_to_a_fixed_joint_or_to_another_move_is_refused(tmp_path):
    leg = linkfab.load(_design(tmp_path))
    assert E.min_part_length(leg) == pytest.approx(6.4)  # 2 × (3 mm pin + 0.2 mm clearance)
    with pytest.raises(EditError) as e:
        edit(leg, {"move": [{"joint": "A", "to": [1.0, 0.0]}]})
    assert str(e.value) == (
        "<dict>: [[move]] #1 (joint 'A' to [1, 0]): would put 'A' 1 mm from 'O', which share "
        "component 'crank'; their pin holes (3.2 mm) need 6.4 mm between centres"
    )
    # two drags onto one point, of two joints of one part ('upper': B, C, E)
    with pytest.raises(
        EditError,
        match=r"\[\[move\]\] #1 \(joint 'C' to \[-50, 20\]\): would "
        r"put 'C' onto 'E', which share component 'upper'",
    ):
        edit(
            leg,
            {"move": [{"joint": "C", "to": [-50.0, 20.0]}, {"joint": "E", "to": [-50.0, 20.0]}]},
        )


# -- 3. degenerate results and unfabricable margins --------------------------------------


def test_a_margin_above_the_bound_is_refused(tmp_path, capsys):
    d = _design(tmp_path)
    s = _spec(
        tmp_path, '[[preserve]]\njoint = "G"\ntolerance = 1000.0\n[limits]\nmargin = 0.9999\n'
    )
    out = tmp_path / "new.toml"
    rc = main(["edit", str(d), "--spec", str(s), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith(f"linkfab: error: {s}: [limits] margin = 0.9999 is above 0.5")
    assert not out.exists()
    assert (
        spec_from_dict({"preserve": [{"joint": "G"}], "limits": {"margin": 0.5}}).limits.margin
        == 0.5
    )


def test_a_part_shorter_than_its_pin_holes_is_never_all_goals_met(tmp_path):
    # 7 mm pins: parts need 2 × 7.2 = 14.4 mm; the crank is 15. With only the crank pin A
    # free, the margin rises as the crank shortens: the guard holds it at 14.4 mm, short of
    # a margin of 0.5. (With every joint free the solver reaches 0.5 with every part
    # longer than 16 mm, by moving F 79 mm.)
    leg = linkfab.load(
        _design(tmp_path, extra="\n[fabrication]\npin_diameter = 7.0\nbar_width = 10.0\n")
    )
    preserve = [{"joint": "G", "tolerance": 1000.0}]
    res = edit(leg, {"preserve": preserve, "limits": {"margin": 0.5, "free": ["A"]}})
    assert not res.met
    assert "part 'crank' (O-A)" in res.message and "14.4 mm" in res.message
    lengths = _part_lengths(res.linkage)
    assert min(lengths.values()) >= 14.4 - 1e-5
    assert lengths[("crank", "O", "A")] == pytest.approx(14.4, abs=1e-3)  # held at the limit
    assert linkfab.simulate(linkfab.loads(res.to_toml())).complete
    assert res.after.term("part length").met


def test_the_part_length_term_and_guard_flag_a_degenerate_design(tmp_path):
    leg = linkfab.load(_design(tmp_path))
    pb = EditProblem(leg, spec_from_dict({"preserve": [{"joint": "G"}], "limits": {"free": ["A"]}}))
    assert [p[0] for p in pb.parts] == ["crank", "j", "k"]
    ok = pb.terms(pb.z_original)[-1]
    assert (ok.name, ok.met, ok.value, ok.limit) == ("part length", True, pytest.approx(15.0), 6.4)
    z = np.array([1.0, 0.0])  # a 1 mm crank: the leg still moves, but the part is no part
    m = pb.simulate(z)
    assert m.complete
    assert pb.broken(m, pb.design(z)).item() and np.all(np.isnan(pb.residuals(z)))
    assert pb.broken(m).item()  # from the motion alone (a part keeps its length)
    assert pb.why_broken(m, pb.design(z)) == ("part", "part 'crank' (O-A)", -1)
    assert not pb.broken(pb.simulate(pb.z_original), pb.design(pb.z_original)).item()
    t = pb.terms(z, m)[-1]
    assert not t.met and t.value == pytest.approx(1.0)
    assert t.describe() == (
        "part 'crank' (O-A) is 1 mm long, shorter than 6.4 mm (its two pin holes and the web "
        "between them): a degenerate part"
    )


def test_a_drag_onto_a_free_joint_of_its_part_keeps_the_part(tmp_path):
    # F dragged onto where E is (part 'f' = E-F): E is free and must make way; before the
    # part guard the editor left E 3.4 mm from F (holes of 3.2 mm: no part)
    leg = linkfab.load(_design(tmp_path))
    e = leg.initial[leg.joint_index("E")].tolist()
    res = edit(
        leg,
        {
            "move": [{"joint": "F", "to": e}],
            "preserve": [{"joint": "G", "tolerance": 1000.0}],
            "solver": {"max_evaluations": 50},
        },
    )
    lengths = _part_lengths(res.linkage)
    assert min(lengths.values()) >= 6.4 - 1e-5
    assert tuple(res.linkage.initial[leg.joint_index("F")]) == tuple(e)
    assert lengths[("f", "E", "F")] >= 6.4 - 1e-5
    assert linkfab.simulate(res.linkage).complete
    assert res.met == (res.after.term("part length").met and res.after.term("move[1] F").met)
