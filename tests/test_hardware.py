"""Tests of linkfab.model.hardware: each fastener kind's real dimensions, the room it
takes beyond a pin's stack, what is bought for it, and the design keys that choose it."""

import dataclasses
import math
from pathlib import Path

import pytest

import linkfab
from linkfab.model import hardware
from linkfab.model.design import Fabrication

ROOT = Path(__file__).resolve().parents[1]
JANSEN = (ROOT / "designs" / "jansen-leg.toml").read_text(encoding="utf-8")


def fab(**kw):
    return dataclasses.replace(Fabrication(), **kw)


def test_m3_kit_reaches_two_layers_below_and_one_above():
    f = fab()  # 3 mm sheet, 0.5 mm gaps, M3, fastener "auto"
    kit = hardware.fastener(f)
    assert kit.kind == "locknut" and kit.size == "M3" and "DIN 985" in kit.designation
    # head side: washer 0.5 + button head 1.65 = 2.15 mm: past the 0.5 mm gap, into the
    # next layer (3.5 mm pitch) only; nut side: washer 0.5 + nut 4.0 + end 1.0 = 5.5 mm
    assert kit.above == pytest.approx(2.15) and kit.below == pytest.approx(5.5)
    assert hardware.keepout_layers(f) == (2, 1)
    assert hardware.keepout_radius(f) == pytest.approx(7.0 / 2 + 0.1)  # the washer
    assert (kit.head.diameter, kit.nut.diameter) == (7.0, 7.0)  # washers, wider than both
    # wider gaps leave the head room between the layers
    assert hardware.keepout_layers(fab(layer_gap=2.5)) == (1, 0)


def test_auto_sizes_and_rods():
    m4 = hardware.fastener(fab(pin_diameter=4.0))
    assert m4.size == "M4" and m4.radius == pytest.approx(4.5)
    m2 = hardware.fastener(fab(pin_diameter=2.0))
    assert m2.kind == "locknut" and "hex nut DIN 934" in m2.designation  # no DIN 985 at M2
    rod = hardware.fastener(fab(pin_diameter=3.175))  # 1/8": a rod with two e-clips
    assert rod.kind == "rod-clip" and "DIN 6799" in rod.designation
    # DIN 6799 size 2.3 (rods of 3 to 4 mm): clip 0.6 thick, groove 0.64 wide, Ø6 fitted;
    # each end: half the axial play 0.1 + groove 0.64 + 0.6 mm of rod past it = 1.34 mm
    assert rod.above == rod.below == pytest.approx(1.34) and rod.radius == pytest.approx(3.0)
    assert hardware.keepout_layers(fab(pin_diameter=3.175), rod) == (1, 1)
    text, items = rod.bom(6.5)
    # the rod is as long as the stack plus both ends, with the grooves 6.7 mm apart
    assert "rod 9.2 mm long" in text and "6.7 mm apart" in text
    assert dict(items)["e-clip DIN 6799 2.3"] == 2


def test_bolt_length_and_cut():
    f = fab()  # 2 layers of room below a stack: 2 · 3.5 + 0.5 = 7.5 mm
    # 10 mm stack: 10 + 2·0.5 + 4 + 1 = 16 → M3x16, 1 mm past the nut: no cut
    assert hardware.bolt_length(f, 10.0) == (16.0, 16.0)
    # 42 mm needs 48 → M3x50 reaches 50 − 42 − 0.5 = 7.5 mm below the stack: fits
    assert hardware.bolt_length(f, 42.0) == (50.0, 50.0)
    # 45 mm needs 51 → M3x55 would reach 9.5 mm: cut to 51
    assert hardware.bolt_length(f, 45.0) == (55.0, 51.0)


def test_bom_says_when_to_cut():
    kit = hardware.fastener(fab())
    desc, items = kit.bom(45.0)
    assert "M3x55 bolt, cut to 51 mm" in desc
    assert dict(items)["M3x55 button head bolt ISO 7380"] == 1
    assert kit.reach_below(45.0) == pytest.approx(51 - 45 - 0.5)  # the cut end, the washer
    desc, _ = kit.bom(42.0)
    assert "M3x50 bolt +" in desc and "cut" not in desc


@pytest.mark.parametrize("kind,d,above,below,radius,buy", [
    # ISO 7380-2 M3 flange 6.9 x 1.65; DIN 439 thin nut 1.8 + 0.5 mm of thread past it
    ("low-profile", 3.0, 1.65, 2.3, 6.9 / 2, "M3x12 flanged button head bolt ISO 7380-2"),
    # a Chicago screw's two flat heads, Ø10 x 1.5; the post: the stack + 0.2 mm play, up
    ("chicago", 5.0, 1.5, 1.5, 5.0, "Chicago screw, post Ø5 x 10 mm, M4 screw"),
    # ISO 7379 Ø6: head Ø10 x 4.5, M5 thread 9.5 long (+1 mm past the DIN 985 nut room)
    ("shoulder", 6.0, 4.5, 10.5, 5.0, "shoulder screw ISO 7379 Ø6 x 10 mm (M5)"),
    # tubular rivet Ø3: head Ø6 x 0.8; DIN 125 washer Ø7 x 0.5 + set end 0.6·d below
    ("rivet", 3.0, 0.8, 0.5 + 1.8, 7.0 / 2, "tubular rivet DIN 7340 Ø3 x 12 mm"),  # washer
])
def test_each_kind_has_its_real_dimensions_and_bom(kind, d, above, below, radius, buy):
    f = fab(pin_diameter=d, fastener=kind)
    kit = hardware.fastener(f)
    assert kit.kind == kind and kit.bought
    assert (kit.above, kit.below) == pytest.approx((above, below))
    assert kit.radius == pytest.approx(max(radius, kit.head.diameter / 2, kit.nut.diameter / 2))
    assert kit.radius == pytest.approx(radius, abs=0.11)
    text, items = kit.bom(9.5)  # a stack of 9.5 mm: three 3 mm parts with two gaps
    assert dict(items)[buy] == 1, items


def test_printed_pins_are_printed_not_bought():
    f = fab(process="fdm", clearance=0.6, fastener="printed")
    kit = hardware.fastener(f)
    # fused to its lowest part (nothing below); its 1.2 mm cap a 0.5 mm layer gap above
    assert not kit.bought and kit.below == 0.0 and kit.above == pytest.approx(0.5 + 1.2)
    assert kit.head.height == pytest.approx(1.2) and kit.head.diameter == pytest.approx(6.0)
    assert hardware.keepout_layers(f, kit) == (0, 1)
    assert kit.bom(10.0)[1] == ()  # nothing to buy
    with pytest.raises(hardware.FastenerError, match='needs process = "fdm"'):
        hardware.fastener(fab(fastener="printed"))
    with pytest.raises(hardware.FastenerError, match="needs a layer_gap of at least 0.3 mm"):
        hardware.fastener(dataclasses.replace(f, layer_gap=0.2))
    with pytest.raises(hardware.FastenerError, match="holds in a hole of at most 5 mm"):
        hardware.fastener(dataclasses.replace(f, clearance=2.4))


@pytest.mark.parametrize("kind,d,words", [
    ("chicago", 3.0, 'fastener "chicago" does not exist for a pin of 3 mm; it comes in pin '
                     "diameters 4, 5, 6 mm"),
    ("locknut", 2.0, 'fastener "locknut" (DIN 985) does not exist for M2'),
    ("shoulder", 3.0, "it comes in pin diameters 4, 5, 6, 8, 10 mm"),
    ("rod-clip", 1.0, "DIN 6799 e-clips fit rods of 1.4 to 31 mm"),
])
def test_a_kind_that_does_not_exist_at_the_diameter_is_named(kind, d, words):
    with pytest.raises(hardware.FastenerError, match=".*".join(map(re_escape, [words]))):
        hardware.fastener(fab(pin_diameter=d, fastener=kind))


def re_escape(s):
    import re

    return re.escape(s)


# -- in a design file ----------------------------------------------------------------------


def jansen(fabrication="", pins=""):
    return linkfab.loads(JANSEN + f"\n[fabrication]\n{fabrication}\n{pins}", source="j.toml")


def test_chicago_screws_on_the_jansen_leg():
    """Chicago screws' flat heads fit between layers 1.5 mm apart: the Jansen leg needs
    4 layers instead of the 5 of its bolts (one of them turned over), and the BOM lists
    a post of each length it needs."""
    bolts = linkfab.assign_layers(jansen())
    assert bolts.count == 5 and bolts.optimal and len(bolts.heads_down) == 1
    lk = jansen('fastener = "chicago"\npin_diameter = 5.0\nlayer_gap = 1.5')
    lay = linkfab.assign_layers(lk)
    assert lay.count == 4 and lay.optimal
    assert set(lay.keepout.values()) == {(0, 0)}  # the heads stay in the gaps
    from linkfab.fabrication.parts import make_parts

    ps = make_parts(lk, lay)
    for pin in ps.pins:
        if pin.kind == "shaft":
            continue
        post = next(i for i, _ in pin.hardware if i.startswith("Chicago screw"))
        length = float(post.split(" x ")[1].split()[0])
        assert length in hardware.CHICAGO_LENGTHS
        assert pin.length + 0.2 <= length < pin.length + 0.2 + 3.0  # the next size up
        ends = {p.name: p for p in ps.fasteners() if p.joint == pin.joint}
        assert ends[f"head-{pin.joint}"].diameter == 10.0
        assert ends[f"head-{pin.joint}"].length == pytest.approx(1.5)


@pytest.mark.parametrize("d,gap", [(4.0, 1.5), (5.0, 1.8), (6.0, 2.3)])
def test_chicago_screws_bring_a_gap_that_holds_their_heads(d, gap):
    """Without a layer_gap of its own, a design fastened with Chicago screws gets the gap
    that holds their heads (head + 0.3 mm), so it needs fewer layers than bolts by
    default: the Jansen leg 4, not 5; a layer_gap in the file wins."""
    lk = jansen(f'fastener = "chicago"\npin_diameter = {d}\nbar_width = 10.0')
    assert lk.fabrication.layer_gap == pytest.approx(gap)
    assert lk.fabrication.layer_gap >= lk.fastener("B").above  # the head fits
    lay = linkfab.assign_layers(lk)
    assert lay.count == 4 and lay.optimal and set(lay.keepout.values()) == {(0, 0)}
    own = jansen(f'fastener = "chicago"\npin_diameter = {d}\nbar_width = 10.0\nlayer_gap = 0.5')
    assert own.fabrication.layer_gap == 0.5 and linkfab.assign_layers(own).count == 5
    per_pin = jansen("", '[pins.B]\nfastener = "locknut"')  # a pin's own kind: no new gap
    assert per_pin.fabrication.layer_gap == 0.5


def test_a_pin_can_have_its_own_kind():
    lk = jansen("", '[pins.B]\nfastener = "rod-clip"')
    assert lk.fastener_kind("B") == "rod-clip" and lk.fastener_kind("C") == "auto"
    assert lk.fastener("B").kind == "rod-clip" and lk.fastener("C").kind == "locknut"
    lay = linkfab.assign_layers(lk)
    assert lay.keepout["B"] == (1, 1) and lay.keepout["C"] in ((2, 1), (1, 2))
    again = linkfab.loads(lk.to_toml(), source="again.toml")
    assert again == lk and dict(again.pin_fasteners) == {"B": "rod-clip"}


@pytest.mark.parametrize("text,words", [
    ('fastener = "velcro"', "[fabrication] fastener must be one of \"auto\", "),
    ('fastener = "chicago"', "pin 'B' ([fabrication] fastener): fastener \"chicago\" does not "
                             "exist for a pin of 3 mm"),
    ('[pins.G]\nfastener = "rivet"', "[pins.G]: 'G' is a joint of one component, not a pin"),
    ('[pins.Z]\nfastener = "rivet"', "[pins.Z]: 'Z' is an undefined joint, not a pin"),
    ('[pins.B]\nfastener = "glue"', "pin 'B': fastener must be one of"),
    ('[pins.B]\nfasten = "rivet"', "pin 'B'"),
    ('process = "fdm"\nfastener = "printed"\nclearance = 0.2',
     "a printed pin needs a clearance of at least 0.4 mm (hole − pin), got 0.2"),
    ('preset = "mdf"', '[fabrication] preset must be one of "laser-wood"'),
])
def test_bad_fastener_keys_name_the_culprit(text, words):
    with pytest.raises(linkfab.DesignError) as e:
        jansen(text) if not text.startswith("[pins") else jansen("", text)
    assert str(e.value).startswith("j.toml: ") and words in str(e.value), str(e.value)


def test_presets_set_the_defaults_a_file_does_not_give():
    fdm = jansen('preset = "fdm"').fabrication
    assert (fdm.process, fdm.clearance, fdm.shaft_clearance, fdm.kerf) == ("fdm", 0.6, 0.3, 0.0)
    acr = jansen('preset = "laser-acrylic"\nclearance = 0.25').fabrication
    assert (acr.process, acr.clearance, acr.kerf) == ("laser", 0.25, 0.1)  # the file wins
    printed = jansen('preset = "fdm"\nfastener = "printed"')
    assert printed.fastener("A").kind == "printed"
    assert math.isclose(printed.fabrication.hole_diameter, 3.6)
