"""Engraved labels on laser sheets: legible (at least MIN_LABEL_HEIGHT tall, or none when a
part is too small), unique on a sheet, and taken from the part's name (as in the BOM),
re-read from the written DXF (ezdxf) and SVG (xml)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import linkfab
from linkfab.fabrication import export as X
from linkfab.fabrication import parts as P
from linkfab.layering.assign import pinned_layering

pytestmark = pytest.mark.xdist_group("test_labels")  # its module fixtures are built once

ROOT = Path(__file__).resolve().parent.parent
SHEET = (300.0, 200.0)


def own_layers(lk):
    """Every component on its own layer (cheap, many spacers; the strandbeest's optimal
    layering takes seconds to find): the pinned stack of a design that pins none."""
    assert all(c.layer is None for c in lk.components.values())
    return pinned_layering(lk, linkfab.simulate(lk))


def written_sheets(lk, ps, d):
    """Nest the flat parts as `linkfab build` does, label and write every sheet; returns
    [(sheet, labels, dxf path, svg path)]."""
    out = []
    for sh in X.nest(ps.flat, SHEET, grow=lk.fabrication.kerf / 2):
        labels = X.sheet_labels(sh, ps)
        dxf, svg = d / f"sheet-{sh.index}.dxf", d / f"sheet-{sh.index}.svg"
        X.write_dxf(sh, labels, dxf)
        X.write_svg(sh, labels, svg)
        out.append((sh, labels, dxf, svg))
    return out


@pytest.fixture(scope="module")
def jansen(tmp_path_factory):
    """The Jansen leg's real sheet: the build's own layering (fast for this design)."""
    lk = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    ps = P.make_parts(lk, linkfab.assign_layers(lk))
    return ps, written_sheets(lk, ps, tmp_path_factory.mktemp("jansen"))


@pytest.fixture(scope="module")
def strandbeest(tmp_path_factory):
    """The strandbeest, a component per layer: 21 spacers, several on one joint."""
    lk = linkfab.load(ROOT / "designs" / "strandbeest-3leg.toml")
    ps = P.make_parts(lk, own_layers(lk))
    return ps, written_sheets(lk, ps, tmp_path_factory.mktemp("strandbeest"))


def engraved(dxf):
    """(text, height, (x, y)) of every TEXT on layer ENGRAVE of a DXF file."""
    import ezdxf

    msp = ezdxf.readfile(dxf).modelspace()
    out = []
    for t in msp.query("TEXT"):
        assert t.dxf.layer == "ENGRAVE"
        _align, at, _ = t.get_placement()
        out.append((t.dxf.text, t.dxf.height, (at.x, at.y)))
    return out


def ring(joint, xy=(0.0, 0.0), width=8.0, hole=3.2):
    """A spacer ring's profile, as make_parts draws it."""
    return P.Profile(np.array([xy], float), width / 2, (P.Hole(tuple(xy), hole, "pin", joint),))


def spacer(joint, layer, prof):
    return SimpleNamespace(name=f"spacer-{joint}-{layer}", kind="spacer", joint=joint, profile=prof)


def on_part(pl, at, h):
    """The label's middle lies on the placed part, h/2 clear of outline and holes."""
    return pl.profile.boundary_distance(at) >= h / 2 - 1e-6 and all(
        math.dist(at, hole.center) >= hole.radius + h / 2 - 1e-6 for hole in pl.profile.holes
    )


# -- the bundled designs' sheets, re-read -----------------------------------------------


@pytest.mark.parametrize("design", ["jansen", "strandbeest"])
def test_sheet_labels_are_legible_unique_and_from_the_name(design, request):
    ps, sheets = request.getfixturevalue(design)
    for sh, labels, dxf, svg in sheets:
        texts = engraved(dxf)
        assert texts, "a sheet with no labels at all"
        assert all(h >= X.MIN_LABEL_HEIGHT - 1e-9 for _, h, _ in texts), texts
        dup = [t for t, n in Counter(t for t, _, _ in texts).items() if n > 1]
        assert not dup, f"sheet {sh.index}: {dup} engraved on more than one part"
        # one text per labelled part, lying on that part, taken from its name
        assert len(texts) == sum(lb is not None for lb in labels.values())
        for text, h, at in texts:
            (pl,) = [pl for pl in sh.placements if pl.profile.boundary_distance(at) > 0]
            assert text == labels[pl.name].text
            assert text in X.label_texts(ps[pl.name]) and text in pl.name
            assert on_part(pl, at, h)
        # the SVG engraves the same texts at the same heights
        ns = {"s": "http://www.w3.org/2000/svg"}
        g = ET.parse(svg).getroot().find("s:g[@id='ENGRAVE']", ns)
        svg_texts = sorted((t.text, round(float(t.get("font-size")), 3)) for t in g)
        assert svg_texts == sorted((t, round(h, 3)) for t, h, _ in texts)


def test_jansen_sheet_labels_every_part(jansen):
    # both spacers carry their joint: before, the C ring's text ran radially (its bounds
    # tie to rounding) and came out 0.58 mm tall
    ps, sheets = jansen
    ((_sh, labels, dxf, _svg),) = sheets
    assert sorted(t for t, _, _ in engraved(dxf)) == sorted(
        ["ground", "crank", "j", "k", "upper", "c", "f", "foot", "O", "C"]
    )
    assert labels["spacer-O-1"].height >= X.MIN_LABEL_HEIGHT
    assert labels["spacer-C-2"].height >= X.MIN_LABEL_HEIGHT
    assert {lb.text for lb in labels.values()} == {X.label_text(p) for p in ps.flat}


def test_strandbeest_spacers_of_one_joint_are_told_apart(strandbeest):
    ps, sheets = strandbeest
    for sh, labels, _dxf, _svg in sheets:
        spacers = [ps[pl.name] for pl in sh.placements if ps[pl.name].kind == "spacer"]
        per_joint = Counter(p.joint for p in spacers)
        assert max(per_joint.values()) >= 2  # the case the old labels got wrong
        # before, label_text gave every spacer of a joint the same text ("O1", "O1", ...)
        assert len({X.label_text(p) for p in spacers}) < len(spacers)
        for p in spacers:
            lb = labels[p.name]
            if per_joint[p.joint] == 1:  # alone on its joint: the joint, legibly
                assert lb is not None and lb.text == p.joint
            else:  # shared: "<joint>-<layer>" from the name, or none where that is too long
                assert lb is None or lb.text == f"{p.joint}-{p.layer}"
        for pl in sh.placements:  # every other part reads its name
            if ps[pl.name].kind != "spacer":
                assert labels[pl.name].text == pl.name


# -- sheet_labels and place_label on made-up sheets -------------------------------------


def test_two_spacers_of_one_joint_no_longer_both_read_DR(tmp_path):
    # 12 mm rings: wide enough for "DR-1" at the minimum height
    parts = [spacer("DR", 1, ring("DR", width=12.0)), spacer("DR", 2, ring("DR", width=12.0))]
    parts.append(spacer("E", 1, ring("E", (30.0, 0.0), width=12.0)))
    assert [X.label_text(p) for p in parts[:2]] == ["DR", "DR"]  # what was engraved
    (sh,) = X.nest(parts, SHEET)
    labels = X.sheet_labels(sh, parts)
    assert {n: lb.text for n, lb in labels.items()} == {
        "spacer-DR-1": "DR-1",
        "spacer-DR-2": "DR-2",
        "spacer-E-1": "E",
    }
    X.write_dxf(sh, labels, tmp_path / "s.dxf")
    texts = engraved(tmp_path / "s.dxf")
    assert sorted(t for t, _, _ in texts) == ["DR-1", "DR-2", "E"]
    assert min(h for _, h, _ in texts) >= X.MIN_LABEL_HEIGHT
    # on 8 mm rings "DR-1" would need 1.3 mm text: no label rather than a tiny one, and
    # never "DR" twice; the lone "E" still reads "E"
    small = [spacer("DR", 1, ring("DR")), spacer("DR", 2, ring("DR")), spacer("E", 1, ring("E"))]
    (sh,) = X.nest(small, SHEET)
    labels = X.sheet_labels(sh, small)
    assert labels["spacer-DR-1"] is None and labels["spacer-DR-2"] is None
    assert labels["spacer-E-1"].text == "E" and labels["spacer-E-1"].height >= 1.5


def test_a_name_is_never_shadowed_by_another_parts_short_text():
    # a bar named "O1-1" and the spacer whose short text would be "O1-1"
    bar = SimpleNamespace(
        name="O1-1",
        kind="bar",
        joint=None,
        profile=P.Profile.around(np.array([[0.0, 0.0], [60.0, 0.0]]), 6.0),
    )
    parts = [bar] + [spacer("O1", k, ring("O1", width=12.0)) for k in (1, 2)]
    (sh,) = X.nest(parts, SHEET)
    labels = X.sheet_labels(sh, {p.name: p for p in parts})
    assert labels["O1-1"].text == "O1-1"
    assert labels["spacer-O1-2"].text == "O1-2"
    # "O1" is shared and "O1-1" is the bar's: only the full name is left, too long here
    assert labels["spacer-O1-1"] is None


def test_place_label_minimum_height():
    # an 8 mm ring around a 3.2 mm hole holds a joint name at 1.8 mm (it was 1.45 mm)
    lb = X.place_label(ring("O1"), "O1")
    assert X.MIN_LABEL_HEIGHT <= lb.height <= 1.9 and lb.angle == 0.0
    assert on_part(SimpleNamespace(profile=ring("O1")), lb.at, lb.height)
    # where the ring's bounds tie by rounding the text still runs along the ring
    off = ring("C", (-24.013535, 31.272097))
    assert X.place_label(off, "C").height == pytest.approx(1.92)
    # too small for a legible label: none, unless asked for any height
    assert X.place_label(ring("O1"), "O1-1") is None
    assert X.place_label(ring("O", width=5.0), "O") is None
    tiny = X.place_label(ring("O1"), "O1-1", min_height=0.0)
    assert 0.0 < tiny.height < X.MIN_LABEL_HEIGHT
    bar = P.Profile.around(np.array([[0.0, 0.0], [20.0, 0.0]]), 4.0)
    assert X.place_label(bar, "bar").height == pytest.approx(3.2)
    assert X.place_label(bar, "a-very-long-part-name-indeed") is None


def test_writers_skip_a_missing_label(tmp_path):
    parts = [spacer("A", 1, ring("A")), spacer("B", 1, ring("B", (20.0, 0.0)))]
    (sh,) = X.nest(parts, SHEET)
    labels = {pl.name: X.place_label(pl.profile, pl.name[7]) for pl in sh.placements}
    labels["spacer-B-1"] = None
    X.write_dxf(sh, labels, tmp_path / "s.dxf")
    X.write_svg(sh, labels, tmp_path / "s.svg")
    assert [t for t, _, _ in engraved(tmp_path / "s.dxf")] == ["A"]
    root = ET.parse(tmp_path / "s.svg").getroot()
    assert [t.text for t in root.iter("{http://www.w3.org/2000/svg}text")] == ["A"]
    del labels["spacer-B-1"]  # a part missing from the labels: no text either
    X.write_dxf(sh, labels, tmp_path / "s2.dxf")
    assert [t for t, _, _ in engraved(tmp_path / "s2.dxf")] == ["A"]


# -- the simulate plot: joints and components named, no label on a pin circle --------------


@pytest.mark.parametrize("design", ["designs/jansen-leg.toml", "designs/klann-walker.toml",
                                    "designs/watt-six-bar.toml",
                                    "designs/strandbeest-3leg.toml",
                                    "tests/fixtures/fourbar-lockup.toml"])
def test_simulate_plot_labels_clear_of_every_joint(design):
    from linkfab.present import figures as F

    lk = linkfab.load(ROOT / design)
    m = linkfab.simulate(lk, strict=False)
    fig = F.motion_figure(lk, m)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    lock = F.lockup(lk, m)
    pose = m.positions[0] if lock is None else m.positions[lock[1]]
    joints = ax.transData.transform(pose)
    marker = F.JOINT_MARKER_PT * fig.dpi / 72
    a, b = ax.transData.transform([[0.0, 0.0], [1.0, 0.0]])
    hole = lk.fabrication.hole_diameter / 2 * float(np.hypot(*(b - a)))
    need = max(marker, hole) + 2.0  # the circle drawn, and a margin
    labels = {t.get_gid(): t for t in fig.findobj(lambda a: (a.get_gid() or "").startswith(
        "label:"))}
    assert {g for g in labels if g.startswith("label:component:")} == {
        f"label:component:{c}" for c in lk.components}
    assert {g for g in labels if g.startswith("label:joint:")} == {
        f"label:joint:{j}" for j in lk.joint_names}
    assert all(labels[f"label:component:{c}"].get_text() == c for c in lk.components)
    for gid, t in labels.items():
        box = t.get_window_extent(renderer)
        gx = np.maximum(np.maximum(box.x0 - joints[:, 0], joints[:, 0] - box.x1), 0.0)
        gy = np.maximum(np.maximum(box.y0 - joints[:, 1], joints[:, 1] - box.y1), 0.0)
        assert np.hypot(gx, gy).min() >= need, gid
