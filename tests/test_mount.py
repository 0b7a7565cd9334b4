"""The motor mount (`fabrication.mount`): a catalogue motor's screw holes in the frame,
its body and screws as solids in the 3D check and in the BOM, for single designs and
machines (issue #12)."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest

import linkfab
from linkfab.checks.interference import check_interference
from linkfab.cli.main import main
from linkfab.fabrication.mount import COUNTERSUNK, motor_mount, screw_volume
from linkfab.fabrication.parts import layer_z, make_parts
from linkfab.kinematics.motion import simulate
from linkfab.layering.assign import assign_layers, pin_spans

ROOT = Path(__file__).resolve().parents[1]
FOURBAR = ROOT / "tests" / "fixtures" / "build-fourbar.toml"
JANSEN = ROOT / "designs" / "jansen-leg.toml"


def with_motor(tmp_path: Path, src: Path, motor: str = "n20") -> Path:
    p = tmp_path / f"{src.stem}-{motor}.toml"
    p.write_text(src.read_text(encoding="utf-8") + f'\n[drive]\nmotor = "{motor}"\n',
                 encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def fourbar_build(tmp_path_factory):
    d = tmp_path_factory.mktemp("mount")
    out = d / "out"
    assert main(["build", str(with_motor(d, FOURBAR)), "-o", str(out)]) == 0
    return out


def test_the_mount_keeps_its_holes_clear_of_the_frames(tmp_path):
    lk = linkfab.load(with_motor(tmp_path, FOURBAR))
    m = motor_mount(lk)
    assert (m.frame, m.joint, m.axis) == ("ground", "O2", (0.0, 0.0))
    # the N20's screws 9 mm apart across the shaft: along the frame bar, one inside it
    assert m.angle == 0.0
    assert m.holes.tolist() == [[-4.5, 0.0], [4.5, 0.0]]
    assert m.hole_diameter == pytest.approx(1.6 + 0.2)
    assert m.screw == (1.6, 3.0, 1.0) and m.screw_length(lk.fabrication) == 6
    # a TT motor's pattern sits 11 mm off the shaft: turned so that it grows the frame bar
    # (along x from O2 to O4) least: 15.16 mm off it in all, 25 as the catalogue draws it
    tt = motor_mount(linkfab.load(with_motor(tmp_path, FOURBAR, "tt")))
    assert math.degrees(tt.angle) == pytest.approx(60.0)
    assert (tt.holes[:, 0] > 0).all() and (tt.holes[:, 0] < 50).all()
    grown = np.abs(tt.holes[:, 1]).sum()  # |-8.75 sin 60° - 11 cos 60°| + |8.75 sin 60° - 5.5|
    assert grown == pytest.approx(2 * 8.75 * math.sin(math.radians(60)), abs=1e-9)
    assert grown < np.hypot(8.75, 11.0) + 11.0


def test_a_single_design_gets_the_motor_mount_body_and_screws(fourbar_build):
    import build123d as bd
    import trimesh

    out = fourbar_build
    rep = json.loads((out / "report.json").read_text())
    parts = {p["name"]: p for p in rep["parts"]}
    for name in ("motor", "screw-motor-1", "screw-motor-2"):
        assert name in parts and name in rep["interference"]["parts"]
        mesh = trimesh.load(out / parts[name]["files"][1], force="mesh")
        assert mesh.is_watertight
        assert mesh.volume == pytest.approx(parts[name]["volume_mm3"], rel=0.01), name
    assert parts["motor"]["volume_mm3"] == pytest.approx(12 * 10 * 24)
    # the frame: two Ø1.8 screw holes at the motor's pattern beside the shaft's bearing
    frame = bd.import_step(out / parts["ground"]["files"][0])
    circles = [e for e in frame.edges() if e.geom_type == bd.GeomType.CIRCLE]
    small = {(round(e.arc_center.X, 6), round(e.arc_center.Y, 6)) for e in circles
             if abs(e.radius - 0.9) < 1e-6}
    assert small == {(-4.5, 0.0), (4.5, 0.0)}
    # the body on the frame's face away from the crank, the screws flush in the other
    lay = rep["layering"]["components"]
    fab = linkfab.load(FOURBAR).fabrication
    z0, z1 = layer_z(fab, lay["ground"])
    asm = bd.import_step(out / "assembly.step")
    solids = {c.label: c for c in asm.children}
    body = solids["motor"].bounding_box()
    up = lay["crank"] < lay["ground"]
    assert (body.min.Z, body.max.Z) == pytest.approx((z1, z1 + 24) if up else (z0 - 24, z0))
    for s in ("screw-motor-1", "screw-motor-2"):
        bb = solids[s].bounding_box()
        face = z0 if up else z1
        assert (bb.max.Z if not up else bb.min.Z) == pytest.approx(face, abs=1e-6)
        assert bb.max.X - bb.min.X == pytest.approx(COUNTERSUNK["M1.6"][0], abs=1e-3)
    rows = list(csv.DictReader((out / "bom.csv").open()))
    bought = {r["part"]: int(r["quantity"]) for r in rows if r["description"] == "purchased"}
    screws = [k for k in bought if k.startswith("M1.6x6 countersunk screw DIN 965")]
    assert len(screws) == 1 and bought[screws[0]] == 2
    assert sum(q for k, q in bought.items() if "N20" in k) == 1  # one motor


def test_the_motor_body_is_in_the_3d_check(tmp_path):
    """The Jansen leg's crank under its frame puts the N20 on the frame's top face,
    where the j and k bars pass over the crank axis: the body collides with both."""
    lk = linkfab.load(with_motor(tmp_path, JANSEN))
    mo = simulate(lk)
    lay = assign_layers(lk, mo)
    ps = make_parts(lk, lay)
    assert {"motor", "screw-motor-1", "screw-motor-2"} <= set(ps.names)
    rep = check_interference(lk, motion=mo, layering=lay, parts=ps, poses=24)
    assert rep.ok  # as laid out: the motor under the frame on layer 0
    body = next(p for p in rep.pairs if {p.a, p.b} == {"j", "motor"})
    assert body.clearance > 0
    layer = dict(lay.layer)
    layer.update(ground=1, crank=0, upper=2)
    flipped = replace(lay, layer=MappingProxyType(layer),
                      pins=MappingProxyType(pin_spans(lk, layer)))
    ps2 = make_parts(lk, flipped)
    assert ps2["motor"].z == pytest.approx((layer_z(lk.fabrication, 1)[1],
                                            layer_z(lk.fabrication, 1)[1] + 24.0))
    rep2 = check_interference(lk, motion=mo, layering=flipped, parts=ps2, poses=24)
    hit = {frozenset((c.a, c.b)) for c in rep2.collisions}
    assert frozenset(("j", "motor")) in hit and frozenset(("k", "motor")) in hit


def test_screw_volume_is_the_solids():
    import build123d as bd

    from linkfab.fabrication.mount import motor_solids

    lk = linkfab.load(JANSEN).replace(drive=replace(linkfab.load(JANSEN).drive, motor="tt"))
    m = motor_mount(lk, angle=0.0)
    body, screws = motor_solids(m, lk.fabrication, 0.0, True)
    assert body.volume == pytest.approx(22.5 * 18.8 * 70.0)
    assert isinstance(screws[0], bd.Solid) or screws[0].volume > 0
    assert screws[0].volume == pytest.approx(screw_volume(m, lk.fabrication), rel=1e-6)
