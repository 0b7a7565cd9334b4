"""Print-in-place FDM (`designs/fourbar-print-in-place.toml`: process "fdm", fastener
"printed"): every pin fused to the lowest part it joins and printed with it, its cap a
layer gap above the top part; `print-in-place.3mf` read back (one object per body, in
mm, each body's volume); nothing to buy for the pins; the 3D check's clearances at the
printed pins (clearance/2 radially, the layer gap under the caps); the refusals."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.fabrication import print_in_place as PIP
from linkfab.fabrication import threemf
from linkfab.model import hardware

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "designs" / "fourbar-print-in-place.toml"
TEXT = DESIGN.read_text(encoding="utf-8")
NS = {"m": threemf.CORE_NS}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("pip") / "fourbar"
    return linkfab.build(DESIGN, out)


def expected_volumes(ps) -> dict[str, float]:
    """body -> its nominal volume: the part (no hole where a pin is fused), plus each
    fused pin above the part's top face and its cap."""
    out = {}
    for name, parts in ps.bodies().items():
        base = ps[name]
        v = base.volume
        for p in parts[1:]:
            r = p.diameter / 2
            h = p.z[1] - max(p.z[0], base.z[1]) if p.kind == "pin" else p.z[1] - p.z[0]
            v += math.pi * r * r * h
        out[name] = v
    return out


def test_every_pin_is_fused_to_its_lowest_part(built):
    ps, fab = built.parts, built.linkage.fabrication
    pins = {p.joint: p for p in PIP.printed(ps)}
    assert set(pins) == {"O4", "A", "B"}  # O2 is the motor's shaft (bought)
    lay = built.layering
    for j, pin in pins.items():
        at = PIP.at_joint(ps, pin)
        low = min(at, key=lambda p: p.layer)
        assert pin.fused == low.name and pin.layer == low.layer == lay.pins[j][0]
        assert pin.material == "PLA" and pin.hardware == ()
        # the fused part has no hole at the pin; every other part's is pin + clearance
        assert not [h for h in low.profile.holes if h.joint == j]
        for p in at:
            if p is not low:
                (h,) = [h for h in p.profile.holes if h.joint == j]
                assert h.diameter == pytest.approx(fab.pin_diameter + fab.clearance)
        # the pin rises one layer gap above the top part, to the cap's underside
        top = max(at, key=lambda p: p.layer)
        assert pin.z[1] == pytest.approx(top.z[1] + fab.layer_gap)
        cap = next(c for c in ps.fasteners() if c.joint == j)
        assert cap.fused == low.name and cap.z == pytest.approx(
            (pin.z[1], pin.z[1] + hardware.PRINTED_CAP))
        assert cap.diameter == pytest.approx(fab.pin_diameter + 2 * hardware.PRINTED_CAP_RIM)


def test_print_in_place_3mf_has_one_object_per_body(built):
    ps = built.parts
    bodies = ps.bodies()
    assert list(bodies) == ["ground", "crank", "coupler", "rocker"]
    root = ET.fromstring(zipfile.ZipFile(built.out_dir / "print-in-place.3mf")
                         .read("3D/3dmodel.model"))
    assert root.get("unit") == "millimeter"
    objects = root.findall("m:resources/m:object", NS)
    assert [o.get("name") for o in objects] == list(bodies)
    pytest.importorskip("lxml", reason="trimesh reads 3MF with lxml (test extra)")
    import trimesh

    scene = trimesh.load(built.out_dir / "print-in-place.3mf")
    assert scene.units == "millimeter" and len(scene.geometry) == 4
    want = expected_volumes(ps)
    # ground: 58 x 8 stadium, 3 mm, Ø3.6 holes for the shaft and 2 mounts, none at O4;
    # the pin 4 mm above it (a gap, the rocker, a gap), the Ø6 x 1.2 cap
    assert ps["ground"].profile.holes[0].joint == "O2" and len(ps["ground"].profile.holes) == 3
    assert want["ground"] == pytest.approx(
        (50 * 8 + math.pi * 16 - 3 * math.pi * 1.8**2) * 3 + math.pi * 1.5**2 * 4
        + math.pi * 3**2 * 1.2)
    lo = min(g.bounds[0][2] for g in scene.geometry.values())
    for name, g in scene.geometry.items():
        assert g.is_watertight, name
        assert g.volume == pytest.approx(want[name], rel=0.005), name
        # assembled in place: the body's height in the stack, the print on z = 0
        assert g.bounds[0][2] - lo == pytest.approx(ps[name].z[0], abs=1e-6)
    assert lo == pytest.approx(0.0, abs=1e-6)
    assert scene.geometry["ground"].bounds[1][2] == pytest.approx(
        3 + 0.5 + 3 + 0.5 + 1.2, abs=1e-6)  # the cap over the rocker at O4
    stl = trimesh.load(built.out_dir / "print" / "print-in-place.stl", force="mesh")
    assert stl.volume == pytest.approx(sum(want.values()), rel=0.005)


def test_one_piece_and_nothing_to_buy_for_the_pins(built):
    rep = json.loads((built.out_dir / "report.json").read_text())["print_in_place"]
    assert rep["bodies"] == 4 and rep["pieces"] == [["ground", "crank", "coupler", "rocker"]]
    rows = linkfab.fabrication.export.bom_rows(built.parts)
    bought = [r["part"] for r in rows if r["kind"] == "hardware"]
    assert bought == ["motor, Ø3 mm round shaft >= 6.5 mm"]  # no bolt, nut, washer, clip
    for r in rows:
        if r["kind"] == "pin":
            assert r["material"] == "PLA" and "printed in place" in r["description"]


def test_the_check_proves_the_print_clearances(built):
    """The pin is tested against every part that turns on it (radial clearance/2), the
    cap against the top part (the layer gap); the pin, its cap and the part at its foot
    are one body (not tested)."""
    fab = built.linkage.fabrication
    rep = built.interference
    assert rep.ok
    attached = {frozenset(p) for p in rep.attached}
    pairs = {frozenset((r.a, r.b)): r for r in rep.pairs}
    for j, base in (("O4", "ground"), ("A", "crank"), ("B", "rocker")):
        assert {frozenset((f"pin-{j}", base)), frozenset((f"head-{j}", base)),
                frozenset((f"pin-{j}", f"head-{j}"))} <= attached
    r = pairs[frozenset(("pin-A", "coupler"))]
    assert r.relation == "hole" and r.exact
    assert r.clearance == pytest.approx(fab.clearance / 2, abs=0.005)  # tessellation
    cap = pairs[frozenset(("head-B", "coupler"))]
    assert cap.clearance == pytest.approx(fab.layer_gap, abs=1e-6)
    pip = json.loads((built.out_dir / "report.json").read_text())["print_in_place"]
    assert pip["nominal"] == {"radial": 0.3, "vertical": 0.5}
    assert pip["radial"] == pytest.approx(0.3, abs=0.005)
    assert pip["vertical"] == pytest.approx(0.5, abs=1e-6)
    assert {p["pin"] for p in pip["pins"]} == {"pin-O4", "pin-A", "pin-B"}


def test_bought_pins_are_not_fused():
    lk = linkfab.loads(TEXT.replace('fastener = "printed"', 'fastener = "auto"'),
                       source="b.toml")
    ps = linkfab.verify(lk, linkfab.BuildOptions(no_check=True)).parts
    assert PIP.printed(ps) == () and all(p.fused is None for p in ps)
    assert all(len(v) == 1 for v in ps.bodies().values())
    assert all(len([h for h in p.profile.holes if h.kind in ("pin", "shaft")]) == len(
        [j for j in lk.components[p.component].joints if j in lk.pins])
        for p in ps.components)


@pytest.mark.parametrize("key, words", [
    ("clearance = 0.3", "pin 'O4' ([fabrication] fastener): a printed pin needs a clearance "
                        "of at least 0.4 mm (hole − pin), got 0.3"),
    ("layer_gap = 0.2", "pin 'O4' ([fabrication] fastener): a printed pin needs a layer_gap "
                        "of at least 0.3 mm"),
    ("clearance = 2.5", "cap (Ø6 mm) holds in a hole of at most 5 mm"),
])
def test_bad_printed_pins_are_refused_naming_the_pin(tmp_path, capsys, key, words):
    name = key.split(" =")[0]
    text = "\n".join(ln for ln in TEXT.splitlines() if not ln.startswith(name + " "))
    src = tmp_path / "bad.toml"
    src.write_text(text + f"\n{key}\n", encoding="utf-8")
    out = tmp_path / "out"
    assert main(["build", str(src), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


def test_a_print_larger_than_the_bed_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["build", str(DESIGN), "-o", str(out), "--bed", "50x50", "--no-check"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "printed in place, the linkage is 58.0 x 42.9 mm" in err[0], err
    assert not out.exists()


PIP_PINS = ("A", "B", "C", "D", "E", "F")


def test_printed_pins_keep_their_caps_on_top():
    """The Jansen leg printed: the layering never turns a printed pin over (a cap under
    the stack would print on supports), although turning pin A would save a layer (the
    bolted leg's 4 with A head down); every pin is fused to its lowest part, its cap
    a layer gap above its top part; one piece."""
    jansen = (ROOT / "designs" / "jansen-leg.toml").read_text(encoding="utf-8")
    lk = linkfab.loads(jansen + '\n[fabrication]\npreset = "fdm"\nfastener = "printed"\n',
                       source="j.toml")
    ver = linkfab.verify(lk, linkfab.BuildOptions(no_check=True))
    ps, lay = ver.parts, ver.layering
    assert lay.count == 5 and not lay.heads_down and lay.optimal
    for j in PIP_PINS:
        pin = ps[f"pin-{j}"]
        at = PIP.at_joint(ps, pin)
        top, low = max(at, key=lambda p: p.layer), min(at, key=lambda p: p.layer)
        assert pin.fused == low.name
        assert pin.z == pytest.approx((low.z[0], top.z[1] + lk.fabrication.layer_gap))
        cap = next(c for c in ps.fasteners() if c.joint == j)
        assert cap.z[0] == pytest.approx(pin.z[1]) and cap.fused == low.name
    # the 8 parts and the spacer ring on the empty layer of A's span, captive on it
    assert sorted(ps.bodies()) == sorted([*lk.components, "spacer-A-3"])
    assert len(PIP.pieces(ps)) == 1
    assert sum(len(v) for v in ps.bodies().values()) == 9 + 2 * 6  # and 6 pins, 6 caps
