"""Plots of failures: `layers --plot` when no stack exists (the parts that meet, where
they meet) and `simulate --plot` when the cycle locks up (the last valid pose, the joint
that cannot be placed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.errors import LayeringError
from linkfab.layering import assign as layers
from linkfab.model import geometry as geo

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures"


def _red_pixels(png: Path) -> int:
    import matplotlib.image as mpimg

    img = mpimg.imread(png)[..., :3]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.count_nonzero((r > 0.6) & (g < 0.45) & (b < 0.45)))


def _by_gid(fig, gid: str) -> list:
    return list(fig.findobj(lambda a: a.get_gid() == gid))


def _title(fig) -> str:
    return fig.axes[0].get_title()


def _no_stack(lk, samples=None):
    m = linkfab.simulate(lk, samples=samples)
    with pytest.raises(LayeringError) as e:
        layers.assign_layers(lk, m)
    return m, e.value


# -- linkfab layers --plot when no stack exists ---------------------------------------------


def test_layers_plot_is_written_when_no_stack_exists(tmp_path, capsys):
    design = str(FIX / "layers-pinned-infeasible.toml")
    assert main(["layers", design, "--samples", "36"]) == 1
    err_plain = capsys.readouterr().err
    png = tmp_path / "no-stack.png"
    assert main(["layers", design, "--samples", "36", "--plot", str(png)]) == 1
    out = capsys.readouterr()
    assert out.err == err_plain  # the same error line, nothing more
    assert "pin 'O1'" in out.err and "'crank2'" in out.err and "Traceback" not in out.err
    assert out.out == ""
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _red_pixels(png) > 2000  # the pin disc and crank2 filled red
    assert not list(tmp_path.glob(".no-stack.png.*"))  # no temporary left behind


def test_no_stack_figure_highlights_the_pin_and_part_at_the_sample_where_they_meet():
    from linkfab.present.figures import no_stack_figure

    lk = linkfab.load(FIX / "layers-pinned-infeasible.toml")
    m, err = _no_stack(lk, samples=36)
    c = err.conflicts[0]
    assert (c.a, c.b, c.pin) == ("O1", "crank2", True) and c.sample > 0
    fig = no_stack_figure(lk, m, err)
    title = _title(fig)
    assert f"no collision-free stack: pin O1 meets crank2 at sample {c.sample}" in title
    assert "crank2 on layer 1" in title  # the pinned layers that make it impossible
    pose = m.positions[c.sample]
    # the culprit part: filled red, its footprint at the sample of the conflict
    (part,) = _by_gid(fig, "conflict:crank2")
    np.testing.assert_allclose(part.get_xy()[:-1], geo.footprint_outline(lk, "crank2",
                                                                         positions=pose))
    at0 = geo.footprint_outline(lk, "crank2", positions=m.positions[0])
    assert np.abs(part.get_xy()[:-1].mean(axis=0) - at0.mean(axis=0)).max() > 5.0  # not sample 0
    assert part.get_facecolor()[:3] == (1.0, 0.0, 0.0)
    # the culprit pin: its hardware disc, red, at the pin's position there
    (disc,) = _by_gid(fig, "conflict:O1")
    np.testing.assert_allclose(disc.center, pose[lk.joint_index("O1")])
    assert disc.radius == layers.pin_keepout(lk)["O1"][0]
    assert disc.get_facecolor()[:3] == (1.0, 0.0, 0.0)
    # named in red; the other parts drawn faintly, not highlighted
    labels = {a.get_gid(): a.get_text() for a in fig.findobj(lambda a: hasattr(a, "get_text"))
              if (a.get_gid() or "").startswith("conflict-label:")}
    assert labels == {"conflict-label:crank2": "crank2 (pinned: layer 1)",
                      "conflict-label:O1": "pin O1"}
    for name in ("frame", "crank1"):
        (faint,) = _by_gid(fig, f"part:{name}")
        assert faint.get_facecolor()[3] < 0.5 and faint.get_facecolor()[0] < 0.9
        np.testing.assert_allclose(faint.get_xy()[:-1],
                                   geo.footprint_outline(lk, name, positions=pose))
    assert not _by_gid(fig, "conflict:frame") and not _by_gid(fig, "conflict:crank1")


def test_no_stack_figure_shows_a_collision_between_samples_at_its_own_pose(tmp_path):
    # crank and post pinned to one layer: they meet only between samples 0 and 1
    text = (FIX / "layers-between-samples.toml").read_text()
    text = text.replace('joints = ["P1", "P2"]\nfixed = true\n',
                        'joints = ["P1", "P2"]\nfixed = true\nlayer = 1\n')
    text = text.replace('joints = ["O", "A"]\n', 'joints = ["O", "A"]\nlayer = 1\n')
    design = tmp_path / "between.toml"
    design.write_text(text)
    lk = linkfab.load(design)
    m, err = _no_stack(lk)
    (c,) = err.conflicts
    assert {c.a, c.b} == {"crank", "post"} and c.sample == 0 and 0 < c.angle < m.angles[1]

    from linkfab.present.figures import no_stack_figure

    fig = no_stack_figure(lk, m, err)
    assert f"no collision-free stack: {c.a} meets {c.b} at sample 0" in _title(fig)
    assert "between samples 0 and 1" in _title(fig)
    pose = linkfab.simulate(lk, angles=[c.angle]).positions[0]
    (crank,) = _by_gid(fig, "conflict:crank")
    np.testing.assert_allclose(crank.get_xy()[:-1],
                               geo.footprint_outline(lk, "crank", positions=pose))
    assert _by_gid(fig, "conflict:post")
    # drawn where they overlap: the two red footprints intersect in the picture
    post = _by_gid(fig, "conflict:post")[0].get_path().vertices
    assert crank.get_path().contains_points(post).any()
    png = tmp_path / "between.png"
    assert main(["layers", str(design), "--plot", str(png)]) == 1
    assert _red_pixels(png) > 2000


def test_no_stack_without_pinned_layers_draws_the_first_rule_named(tmp_path, capsys):
    png = tmp_path / "legs.png"
    design = FIX / "layers-two-legs-one-crank.toml"
    assert main(["layers", str(design), "--samples", "36", "--plot", str(png)]) == 1
    assert "no collision-free stack of layers exists" in capsys.readouterr().err
    assert _red_pixels(png) > 1000

    from linkfab.present.figures import no_stack_figure

    lk = linkfab.load(design)
    m, err = _no_stack(lk, samples=36)
    first = err.conflicts[0]
    fig = no_stack_figure(lk, m, err)
    title = _title(fig)
    assert f"pin {first.a} meets {first.b} at sample {first.sample}" in title
    assert f"{len(err.conflicts) - 1} more rules" in title
    red = {a.get_gid() for a in fig.findobj(lambda a: (a.get_gid() or "").startswith(
        "conflict:"))}
    assert red == {f"conflict:{first.a}", f"conflict:{first.b}"}
    assert len(_by_gid(fig, "conflict-label:" + first.b)) == 1
    assert sum(1 for _ in fig.findobj(lambda a: (a.get_gid() or "").startswith("part:"))) == (
        len(lk.components) - 1)


# -- linkfab simulate --plot when the cycle locks up ------------------------------------------


def _lockup_fourbar(tmp_path) -> Path:
    text = (FIX / "fourbar-lockup.toml").read_text().replace("samples = 360", "samples = 36")
    path = tmp_path / "lock.toml"
    path.write_text(text)
    return path


def _joint_markers(fig):
    """The joints drawn by draw_linkage: the line of white 'o' markers."""
    (line,) = [ln for ln in fig.axes[0].get_lines()
               if ln.get_marker() == "o" and ln.get_markerfacecolor() == "white"]
    return line.get_xydata()


def test_lockup_plot_shows_the_last_valid_pose_and_marks_the_joint(tmp_path, capsys):
    from linkfab.present.figures import motion_figure

    design = _lockup_fourbar(tmp_path)
    png = tmp_path / "lock.png"
    assert main(["simulate", str(design), "--plot", str(png)]) == 1
    assert "locks up at sample 14" in capsys.readouterr().err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lk = linkfab.load(design)
    m = linkfab.simulate(lk, strict=False)
    assert int(np.argmin(m.valid)) == 14 and m.valid[:14].all()
    fig = motion_figure(lk, m)
    np.testing.assert_allclose(_joint_markers(fig), m.positions[13])  # not sample 0
    assert not np.allclose(m.positions[13], m.positions[0])
    (x,) = [a for a in _by_gid(fig, "lockup") if hasattr(a, "get_marker")]
    assert x.get_marker() == "x" and x.get_color() == "red"
    np.testing.assert_allclose(x.get_xydata(), [m.positions[13, lk.joint_index("C")]])
    texts = [a.get_text() for a in _by_gid(fig, "lockup") if hasattr(a, "get_text")]
    assert texts == ["C: cannot be placed at sample 14"]
    assert "locks up at sample 14" in _title(fig) and "last valid pose: sample 13" in _title(fig)


def test_lockup_plot_marks_the_joint_that_fails_not_those_placed_from_it(tmp_path):
    from linkfab.present.figures import motion_figure

    # Jansen leg with a longer crank: D (from A and B) cannot be placed at 150°, and F, G
    # (placed from D) are undefined there too; only D is the cause
    text = (ROOT / "designs" / "jansen-leg.toml").read_text()
    text = text.replace("A = [15.000000, 0.000000]", "A = [22.0, 0.0]").replace(
        "samples = 360", "samples = 36")
    lk = linkfab.loads(text)
    m = linkfab.simulate(lk, strict=False)
    with pytest.raises(linkfab.LockupError) as e:
        linkfab.simulate(lk)
    i = e.value.sample
    bad = [n for n, p in zip(lk.joint_names, m.positions[i]) if not np.isfinite(p).all()]
    assert e.value.joint == "D" and set(bad) == {"D", "F", "G"}
    fig = motion_figure(lk, m)
    np.testing.assert_allclose(_joint_markers(fig), m.positions[i - 1])
    texts = [a.get_text() for a in _by_gid(fig, "lockup") if hasattr(a, "get_text")]
    assert texts == [f"D: cannot be placed at sample {i}"]
    # a complete cycle: sample 0, no lock-up mark
    ok = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    fig = motion_figure(ok, linkfab.simulate(ok, samples=36, strict=False))
    np.testing.assert_allclose(_joint_markers(fig), ok.initial, atol=1e-9)
    assert not _by_gid(fig, "lockup") and "locks up" not in _title(fig)
