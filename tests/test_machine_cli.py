"""`linkfab simulate`, `layers`, `check` and `animate` on machine files (issue #12).

A two-module machine (two Jansen legs half a turn apart, 15 layers) keeps the 3D check
short; simulate and animate run on the bundled strandbeest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from linkfab.cli.main import main
from linkfab.kinematics.motion import simulate
from linkfab.model.machine import load_machine

ROOT = Path(__file__).resolve().parents[1]
BEEST = ROOT / "designs" / "machines" / "strandbeest-6leg.toml"
KLANN = ROOT / "designs" / "machines" / "klann-4leg.toml"
JANSEN = ROOT / "designs" / "jansen-leg.toml"
FOURBAR = ROOT / "tests" / "fixtures" / "build-fourbar.toml"


def two_legs(tmp_path: Path, phases=(0.0, 180.0), extra: str = "") -> Path:
    mods = "".join(f'\n[[modules]]\ndesign = "{JANSEN}"\nphase = {p}\n' for p in phases)
    p = tmp_path / "two.toml"
    p.write_text(f'format = 1\nname = "two legs"\n[drive]\nmotor = "n20"\n{extra}{mods}',
                 encoding="utf-8")
    return p


def cli(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_simulate_a_machine_reports_its_cycle_and_the_gait_of_all_feet(tmp_path, capsys):
    js = tmp_path / "m.json"
    rc, out, err = cli(capsys, "simulate", BEEST, "--range", "--json", js)
    assert rc == 0, err
    assert out.startswith("machine: 3 modules on one crankshaft at phases 0° (pair), "
                          "120° (pair), 240° (pair); 6 legs, 6 feet, 1 motor (n20")
    assert "motors: 3  samples: 360" in out and "cycle: complete" in out
    assert "gait: 6 feet (m1_G, m1x_G, m2_G, m2x_G, m3_G, m3x_G): stride 58.75 mm" in out
    assert "statically unstable: 2 feet on the ground" in out
    assert "input: full turn" in out
    data = json.loads(js.read_text())
    assert data["gait"]["feet"] == ["m1_G", "m1x_G", "m2_G", "m2x_G", "m3_G", "m3x_G"]
    assert data["gait"]["min_feet_in_contact"] == 2 and data["gait"]["stable"] is False
    assert data["gait"]["stride_mm"] == pytest.approx(58.75, abs=0.01)
    assert [m["phase_deg"] for m in data["machine"]["modules"]] == [0.0, 120.0, 240.0]
    assert data["machine"]["modules"][1]["feet"] == ["m2_G", "m2x_G"]
    assert data["range"]["full_turn"] is True
    # the positions written are the machine's: module 2 is module 1 a third of a turn on
    g1, g2 = (np.array(data["positions"][j]) for j in ("m1_G", "m2_G"))
    assert g1.shape == (360, 2)
    assert np.abs(g2 - np.roll(g1, -120, axis=0)).max() < 1e-6


def test_simulate_a_machine_with_samples(tmp_path, capsys):
    csv = tmp_path / "m.csv"
    rc, out, err = cli(capsys, "simulate", KLANN, "--samples", "90", "--csv", csv)
    assert rc == 0, err
    assert "motors: 4  samples: 90" in out and "gait: 4 feet" in out
    rows = csv.read_text().splitlines()
    assert len(rows) == 91  # a header and 90 samples
    head = rows[0].split(",")
    assert head[:4] == ["sample", "angle_deg", "valid", "margin"] and "m4_P33_y" in head
    y = [float(r.split(",")[head.index("m4_P33_y")]) for r in rows[1:]]
    want = simulate(load_machine(KLANN).with_samples(90).linkage).joint("m4_P33")[:, 1]
    assert np.allclose(y, want, atol=1e-6)


def test_layers_of_a_machine_stack_its_modules(tmp_path, capsys):
    js, png = tmp_path / "l.json", tmp_path / "l.png"
    rc, out, err = cli(capsys, "layers", two_legs(tmp_path), "--json", js, "--plot", png)
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("machine: 2 modules on one crankshaft at phases 0°, 180°")
    assert "2 modules, 15 layers (frame plates on layers 0, 7, 14)" in lines[1]
    assert "motor shaft 6.5 mm of its 10 mm" in lines[1]
    assert lines[2].startswith("  module 1 (") and "8 layers, machine layers 0–7" in lines[2]
    assert "8 layers, machine layers 7–14" in lines[3]
    data = json.loads(js.read_text())
    assert data["count"] == 15
    assert data["components"]["frame1"] == 7
    mach = data["machine"]
    assert mach["frames"] == {"frame0": 0, "frame1": 7, "frame2": 14}
    assert [s["machine_layers"] for s in mach["stack"]] == [[0, 7], [7, 14]]
    assert [s["layering"]["count"] for s in mach["stack"]] == [8, 8]
    assert mach["shaft"] == {"needed_mm": 6.5, "motor_shaft_mm": 10.0}
    # every module's parts within its frames' layers
    m = load_machine(two_legs(tmp_path))
    layer = data["components"]
    for mod, (lo, hi) in zip(m.modules, ([0, 7], [7, 14])):
        assert all(lo < layer[c] < hi for c in mod.components), mod.label
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_check_a_machine_is_the_3d_check_of_the_whole_machine(tmp_path, capsys):
    js, page = tmp_path / "c.json", tmp_path / "c.html"
    rc, out, err = cli(capsys, "check", two_legs(tmp_path), "--poses", "24", "--json", js,
                       "--html", page)
    assert rc == 0, err
    html = page.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "<title>two legs: linkfab check</title>" in html
    assert "no collisions; least clearance" in html and '"screw-motor-1"' in html
    assert "no collisions" in out and "checked in 2 bands of the stack" in out
    data = json.loads(js.read_text())
    assert data["ok"] is True and data["collisions"] == []
    names = set(data["parts"])
    for n in ("motor", "screw-motor-1", "screw-motor-2", "frame0", "frame1", "frame2",
              "shaft-J0", "journal-J1", "m1_web0", "m2_web1", "throw-m1", "standoff-S1-1",
              "standoff-S3-2", "m1_foot", "m2_foot", "pin-S1", "head-S1", "nut-S1"):
        assert n in names, n
    assert any(n.startswith("head-") for n in names) and any(n.startswith("nut-") for n in
                                                             names)
    assert data["machine"]["modules"] == 2 and data["machine"]["layers"] == 15
    assert data["poses"] >= 24  # the poses asked for, plus the least-clearance sample


def test_animate_a_machine_draws_every_module(tmp_path, capsys):
    from PIL import Image

    gif = tmp_path / "a.gif"
    rc, out, err = cli(capsys, "animate", BEEST, "-o", gif, "--frames", "12", "--size",
                       "320x240")
    assert rc == 0, err
    assert "12 frames at 320x240; coloured by layer (25 layers)" in out
    assert "walker: feet m1_G, m1x_G, m2_G, m2x_G, m3_G, m3x_G" in out
    im = Image.open(gif)
    assert im.n_frames == 12 and im.size == (320, 240)


@pytest.mark.parametrize("command", ["simulate", "layers", "check", "animate"])
def test_a_malformed_machine_file_exits_2_for_every_command(tmp_path, capsys, command):
    bad = tmp_path / "bad.toml"
    bad.write_text('format = 1\nname = "x"\n[[modules]]\ndesign = "missing.toml"\n',
                   encoding="utf-8")
    out = tmp_path / ("a.gif" if command == "animate" else "o.json")
    argv = [command, bad] + (["-o", out] if command == "animate" else ["--json", out])
    rc, _, err = cli(capsys, *argv)
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("linkfab: error: ")
    assert "module 1" in err and "missing.toml" in err and "Traceback" not in err
    assert not out.exists()


def test_a_machine_without_a_stack_exits_1_naming_the_module(tmp_path, capsys):
    """Through-axles forced where the k bar passes over B: layers, check and animate
    refuse with the module, part, pin and sample; nothing is written."""
    m = two_legs(tmp_path, extra='[machine]\npivots = "axles"\n')
    for command in ("layers", "check", "animate"):
        out = tmp_path / ("a.gif" if command == "animate" else "o.json")
        argv = [command, m] + (["-o", out] if command == "animate" else ["--json", out])
        rc, _, err = cli(capsys, *argv)
        assert rc == 1, (command, err)
        assert "module 1 (" in err and "pin 'axle_B'" in err and "at sample" in err, err
        assert not out.exists()


def test_simulate_a_machine_traces_are_its_modules_feet(capsys):
    m = load_machine(BEEST)
    mo = simulate(m.linkage)
    rc, out, _ = cli(capsys, "simulate", BEEST)
    assert rc == 0
    for f in m.feet:
        y = mo.joint(f)[:, 1]
        assert f"trace {f}: " in out and f"y [{y.min():.2f}, {y.max():.2f}]" in out


def test_layers_says_which_pivots_stay_posts_and_why(tmp_path, capsys):
    """The Jansen leg's k bar passes 5.91 mm from B (README): 2.09 mm into B's 4 mm disc
    (its spacer ring), so no column from B to the far plate: every B is a post."""
    js = tmp_path / "l.json"
    rc, out, err = cli(capsys, "layers", BEEST, "--json", js)
    assert rc == 0, err
    assert "held at one end (posts glued into one plate): 6 pivots" in out
    assert ("m1_B (module 1, in frame1): 'm1_k' sweeps across its column to frame0: deepest "
            "at sample 192 (192.0°), 2.09 mm into the pin's 4 mm disc") in out
    piv = {p["pivot"]: p for p in json.loads(js.read_text())["machine"]["pivots"]}
    assert sorted(piv) == ["m1_B", "m1x_B", "m2_B", "m2x_B", "m3_B", "m3x_B"]
    for name, p in piv.items():
        assert p["support"] == "one end" and p["crossed_by"]["part"] == name.replace("B", "k")
        assert p["crossed_by"]["overlap_mm"] == pytest.approx(2.09, abs=0.005)
    # the mirror image meets its k at the mirrored crank angle: 180 - 192 = -12 = 348
    assert piv["m1x_B"]["crossed_by"]["sample"] == 348
    assert piv["m2_B"]["crossed_by"]["sample"] == (192 - 120) % 360


def test_a_pivot_clear_in_its_own_module_is_held_at_both_ends(tmp_path, capsys):
    """A four-bar module under a mirrored Jansen pair: the pair's legs pass over the
    four-bar's rocker pivot O4 (so no axle through every plate), but nothing of the
    four-bar module does: O4 is a dowel glued flush into frame0 and frame1, in the
    layering (it spans the module) and the 3D check (no hardware beyond the plates)."""
    from linkfab.pipeline.machine import check_machine

    m = tmp_path / "mixed.toml"
    m.write_text(f'format = 1\nname = "mixed"\n[drive]\nmotor = "n20"\n[fabrication]\n'
                 f'process = "laser"\n[[modules]]\ndesign = "{FOURBAR}"\nphase = 0.0\n'
                 f'[[modules]]\ndesign = "{JANSEN}"\nphase = 90.0\nmirror = true\n',
                 encoding="utf-8")
    mach = load_machine(m)
    assert mach.two_sided == {"m1_O4"} and not mach.axles
    lk = mach.linkage
    assert [f for f in mach.frames if "m1_O4" in lk.components[f].joints] == ["frame0",
                                                                              "frame1"]
    js = tmp_path / "l.json"
    rc, out, err = cli(capsys, "layers", m, "--json", js)
    assert rc == 0, err
    assert "held at both ends (by both plates of their module): m1_O4 (frame0 + frame1)" in out
    data = json.loads(js.read_text())
    assert data["pins"]["m1_O4"]["layers"] == [0, data["components"]["frame1"]]
    assert data["pins"]["m1_O4"]["hardware_layers"] == {"below": 0, "above": 0}
    assert data["pins"]["m1_O4"]["components"] == ["frame0", "frame1", "m1_rocker"]
    res = check_machine(mach, poses=12)
    assert res.report.ok, res.report.first
    post = res.parts["post-m1_O4"]
    fab = lk.fabrication
    f1 = res.stack.layering.layer["frame1"]
    assert post.z == pytest.approx((0.0, f1 * (fab.thickness + fab.layer_gap) + fab.thickness))
    assert "glued flush into frame0 and frame1" in post.description
    names = {p.name for p in res.parts} | {p.name for p in res.parts.fasteners()}
    assert not {"clip-m1_O4", "head-m1_O4", "nut-m1_O4"} & names
    assert "post-m1_O4" in res.report.parts
    assert {"clip-m2_B", "clip-m2x_B"} <= set(res.report.parts)  # the pair's posts
