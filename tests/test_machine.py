"""Machines (issue #12): modules on one crankshaft, their stack, parts, 3D check and build.

The two bundled machines are built once per module (about 25 s and 15 s); the refusals
use one-module machines. Timings are measured in tests/bench/bench_machine.py."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest

from linkfab.cli.main import main
from linkfab.errors import DesignError, InterferenceError, LayeringError
from linkfab.fabrication.machine_parts import machine_parts
from linkfab.kinematics.motion import simulate
from linkfab.layering.assign import pin_spans
from linkfab.model import geometry as geo
from linkfab.model.design import load
from linkfab.model.machine import is_machine, load_machine, loads_machine
from linkfab.pipeline.machine import (
    ShaftError,
    collisions_text,
    layer_module,
    machine_interference,
    verify_machine,
)
from linkfab.pipeline.stages import BuildOptions

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "designs"
BEEST = DESIGNS / "machines" / "strandbeest-6leg.toml"
KLANN = DESIGNS / "machines" / "klann-4leg.toml"
JANSEN = DESIGNS / "jansen-leg.toml"
KLANN_LEG = DESIGNS / "klann-walker.toml"


def machine_text(*modules: tuple[str, float, bool], extra: str = "") -> str:
    mods = "".join(f'\n[[modules]]\ndesign = "{d}"\nphase = {p}\nmirror = {str(m).lower()}\n'
                   for d, p, m in modules)
    return f'format = 1\nname = "test machine"\n{extra}\n{mods}'


def write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def leftovers(parent: Path, name: str) -> list[Path]:
    return [p for p in parent.iterdir() if p.name.startswith(f".{name}.")]


# -- the model ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def beest():
    return load_machine(BEEST)


def test_machine_file_names_modules_phases_and_mirrors(beest):
    assert is_machine(BEEST) and is_machine(KLANN) and not is_machine(JANSEN)
    assert [m.phase for m in beest.modules] == [0.0, 120.0, 240.0]
    assert all(m.mirror and m.legs == 2 for m in beest.modules)
    assert beest.feet == ("m1_G", "m1x_G", "m2_G", "m2x_G", "m3_G", "m3x_G")
    assert beest.journals == ("J0", "J1", "J2", "J3")
    assert beest.frames == ("frame0", "frame1", "frame2", "frame3")
    assert beest.drive.motor == "n20" and beest.axis == (0.0, 0.0)
    lk = beest.linkage
    assert len(lk.motors) == 3  # the crankshaft drives each module's web0
    assert [m.joint for m in lk.motors] == ["J0", "J1", "J2"]
    assert [m.drives for m in lk.motors] == ["m1_web0", "m2_web0", "m3_web0"]
    assert lk.components["m2_web0"].joints == ("J1", "m2_A")
    assert lk.components["m2_web1"].joints == ("J2", "m2_A")
    # one throw carries both legs of a pair
    assert set(lk.components_of("m1_A")) == {"m1_web0", "m1_web1", "m1_j", "m1_k", "m1x_j",
                                             "m1x_k"}
    m2 = beest.modules[1]
    assert m2.label == "module 2 (../jansen-leg.toml, phase 120°, mirrored pair)"
    assert beest.module_of("m2x_foot") is m2 and beest.module_of("frame1") is None


def test_throws_sit_at_the_phases(beest):
    lk = beest.linkage
    for m in beest.modules:
        a = lk.initial[lk.joint_index(m.throw)]
        assert np.hypot(*a) == pytest.approx(15.0, abs=1e-9)  # m = 15, Jansen's crank
        assert math.degrees(math.atan2(a[1], a[0])) % 360 == pytest.approx(m.phase, abs=1e-9)


def test_the_mirror_image_is_the_leg_mirrored_about_the_crank_axis(beest):
    leg = load(JANSEN)
    lk = beest.linkage
    mo = simulate(lk)
    phi = mo.angles
    # the mirror image of the leg at crank angle a is the mirrored leg at pi - a
    ref = simulate(leg, angles=np.pi - phi).positions
    for j in ("C", "D", "E", "F", "G"):
        got = mo.joint(f"m1x_{j}")
        want = ref[:, leg.joint_index(j)] * np.array([-1.0, 1.0])
        assert np.abs(got - want).max() < 1e-9
    assert lk.initial[lk.joint_index("m1x_B")].tolist() == [38.0, -7.8]  # its own pivot
    # and module 2 is module 1, 120 samples (120 degrees) ahead
    for j in ("m1_G", "m1x_G", "m1_C"):
        k = j.replace("m1", "m2", 1)
        assert np.abs(mo.joint(k) - np.roll(mo.joint(j), -120, axis=0)).max() < 1e-9


def test_legs_sweep_over_the_crank_axis_so_no_straight_axle_fits():
    """README's numbers: the bars on the throw pass over the crank axis."""
    leg = load(JANSEN)
    m = simulate(leg, samples=36_000)
    o = leg.initial[leg.joint_index("O")]
    near, cover = {}, {}
    r = 0.5 * leg.fabrication.bar_width
    for c in ("j", "k"):
        a, b = (m.joint(x) for x in leg.components[c].joints)
        d = geo.point_segment_distance(o, a, b)
        near[c] = float(d.min())
        cover[c] = float(np.mean(d < r + 1.6))  # over a 3 mm axle in its 3.2 mm hole
    assert near["j"] < 1e-3 and near["k"] < 1e-3  # their centre lines cross the axis
    assert cover["j"] == pytest.approx(0.171, abs=0.002)
    assert cover["k"] == pytest.approx(0.159, abs=0.002)
    kl = load(KLANN_LEG)
    mk = simulate(kl, samples=36_000)
    a, b = (mk.joint(x) for x in ("P29", "P35"))  # the connecting rod's long side
    o = kl.initial[kl.joint_index("P15")]
    assert float(geo.point_segment_distance(o, a, b).min()) < 0.01


def test_fixed_pivots_the_legs_pass_over_are_posts(beest):
    # the Jansen leg's k bar passes 5.91 mm from B (at 191.6°): no through-axle there,
    # B's disc (4 mm: a spacer ring, the M3 washer) and the bar's half width need 8 mm
    leg = load(JANSEN)
    m = simulate(leg, samples=36_000)
    a, b = (m.joint(x) for x in ("A", "D"))
    d = geo.point_segment_distance(leg.initial[leg.joint_index("B")], a, b)
    assert float(d.min()) == pytest.approx(5.91, abs=0.01) and int(np.argmin(d)) == 19160
    assert dict(beest.axles) == {}
    assert sorted(beest.posts) == ["m1_B", "m1x_B", "m2_B", "m2x_B", "m3_B", "m3x_B"]
    assert beest.posts["m2x_B"] == (38.0, -7.8)
    lk = beest.linkage
    for s in beest.standoffs:  # standoffs through every plate
        assert set(lk.components_of(s)) == set(beest.frames)


def test_module_layering_puts_the_frames_at_both_ends(beest):
    lay = layer_module(beest.with_post_side("above"), beest.modules[0])
    assert lay.count == 9 and lay.optimal
    assert lay.layer["frame0"] == 0 and lay.layer["frame1"] == 8
    assert lay.keepout["m1_A"] == (0, 0)  # the throw is flush in its webs
    webs = (lay.layer["m1_web0"], lay.layer["m1_web1"])
    assert lay.pins["m1_A"] == webs
    for j in ("m1_j", "m1_k", "m1x_j", "m1x_k"):  # on the throw, between the webs
        assert webs[0] < lay.layer[j] < webs[1]
    for p, (lo, hi) in lay.pins.items():  # no hardware reaches the frames
        if p in ("m1_A", "J0", "J1") or p.startswith("S") or p.endswith("_B"):
            continue
        below, above = lay.keepout[p]
        assert lo - below > 0 and hi + above < 8, p


# -- bad input ---------------------------------------------------------------------------------


def run(tmp_path, capsys, machine: Path, out: Path | None = None) -> tuple[int, str]:
    out = out or tmp_path / "out"
    rc = main(["build", str(machine), "-o", str(out)])
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize("text, words", [
    ("format = 1\nname = 'x'\n[[modules]\n", "malformed TOML"),
    ("format = 2\nname = 'x'\n[[modules]]\ndesign = 'a.toml'\n", "unsupported format 2"),
    ("format = 1\nname = 'x'\nmodules = []\n", "non-empty array"),
    ("format = 1\nname = 'x'\n[[modules]]\ndesign = 'J'\nphse = 3\n", "unknown key 'phse'"),
    ("format = 1\nname = 'x'\n[[modules]]\ndesign = 'J'\nmirror = 'yes'\n",
     "mirror must be true or false"),
    ("format = 1\nname = 'x'\n[[modules]]\ndesign = 'missing.toml'\n",
     "missing.toml: no such design file"),
    ("format = 1\nname = 'x'\n[drive]\nmotor = 'sg90'\n[[modules]]\ndesign = 'J'\n",
     "turns through a limited range"),
    ("format = 1\nname = 'x'\n[machine]\npivots = 'glued'\n[[modules]]\ndesign = 'J'\n",
     "[machine] pivots must be one of"),
    ("format = 1\nname = 'x'\n[[modules]]\ndesign = 'F'\n", "2 motors"),
])
def test_malformed_machine_files_exit_2(tmp_path, capsys, text, words):
    text = text.replace("'J'", f"'{JANSEN}'").replace(
        "'F'", f"'{ROOT / 'tests' / 'fixtures' / 'fivebar-two-motors.toml'}'")
    rc, err = run(tmp_path, capsys, write(tmp_path, text))
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("linkfab: error: ") and words in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists() and not leftovers(tmp_path, "out")


def test_modules_that_do_not_share_the_shaft_axis_are_refused(tmp_path, capsys):
    lk = load(JANSEN)
    moved = lk.replace(initial=lk.initial + np.array([5.0, 0.0]))
    (tmp_path / "moved.toml").write_text(moved.to_toml(), encoding="utf-8")
    m = write(tmp_path, machine_text((str(JANSEN), 0, False), ("moved.toml", 90, False)))
    rc, err = run(tmp_path, capsys, m)
    assert rc == 2
    assert "module 2 (moved.toml): its crank axis 'O' is at (5, 0), not on the machine's " \
           "shaft axis (0, 0)" in err
    assert not (tmp_path / "out").exists()


def test_a_motor_shaft_too_short_for_the_stack_exits_1(tmp_path, capsys):
    # 6 mm sheets: frame0 (6) + a gap + m1_web0 (6) = 12.5 mm of the N20's 10 mm shaft
    extra = '[drive]\nmotor = "n20"\n[fabrication]\nthickness = 6.0\n'
    m = write(tmp_path, machine_text((str(JANSEN), 0, False), extra=extra))
    with pytest.raises(ShaftError) as e:
        verify_machine(m)
    assert (e.value.need, e.value.length) == (12.5, 10.0)
    rc, err = run(tmp_path, capsys, m)
    assert rc == 1 and err.count("\n") == 1
    assert err.startswith("linkfab: refused, nothing written: ")
    assert "module 1" in err and "'m1_web0'" in err and "12.5 mm" in err and "sample" in err
    assert not (tmp_path / "out").exists() and not leftovers(tmp_path, "out")
    # the TT motor's 8.5 mm shaft on 4.5 mm sheets: 5 + 4.5 = 9.5 mm needed
    m = write(tmp_path, machine_text((str(JANSEN), 0, False),
                                     extra='[drive]\nmotor = "tt"\n[fabrication]\n'
                                           'thickness = 4.5\n'))
    with pytest.raises(ShaftError, match=r"Ø5.4 mm double-D shaft .* 8.5 mm free.* 9.5 mm"):
        verify_machine(m)


def test_a_module_passing_over_another_modules_axle_exits_1(tmp_path, capsys):
    """Through-axles forced: the k bar passes over the pivot B (5.91 mm from it, inside
    the pin's disc and the bar's width): refused, naming the module, part, pin, sample."""
    m = write(tmp_path, machine_text((str(JANSEN), 0, False), (str(JANSEN), 180, False),
                                     extra='[machine]\npivots = "axles"\n'))
    with pytest.raises(LayeringError) as e:
        verify_machine(m)
    text = str(e.value)
    assert "module 1 (" in text and "pin 'axle_B'" in text and "'m1_k'" in text
    assert "at sample" in text
    rc, err = run(tmp_path, capsys, m)
    assert rc == 1 and "pin 'axle_B'" in err and not (tmp_path / "out").exists()


def test_fabrication_must_agree_or_be_the_machines(tmp_path):
    lk = load(JANSEN)
    thick = lk.replace(fabrication=lk.fabrication.__class__(thickness=4.0))
    (tmp_path / "thick.toml").write_text(thick.to_toml(), encoding="utf-8")
    text = machine_text((str(JANSEN), 0, False), ("thick.toml", 180, False))
    with pytest.raises(DesignError, match=r"module 2 \(thick.toml\): its \[fabrication\] "
                                          r"thickness = 4.0 differs from module 1's 3.0"):
        loads_machine(text, "m.toml", tmp_path)
    m = loads_machine(text + "\n[fabrication]\nthickness = 4.0\n", "m.toml", tmp_path)
    assert m.fabrication.thickness == 4.0


def test_phases_cannot_make_modules_meet(tmp_path):
    """Two modules at the same phase, or any other: a frame plate between every two
    modules, every module's hardware inside its own band of layers."""
    m = write(tmp_path, machine_text((str(JANSEN), 0, False), (str(JANSEN), 0, False)))
    v = verify_machine(m)
    assert v.interference is not None and v.interference.ok
    fab = v.machine.fabrication
    pitch = fab.thickness + fab.layer_gap
    for ml in v.modules:
        lo, hi = ml.base * pitch, (ml.base + ml.top) * pitch + fab.thickness
        mine = [p for p in list(v.parts) + list(v.parts.fasteners())
                if v.machine.module_of(p.component or p.joint or "") is ml.module
                and p.kind not in ("journal", "shaft")]  # (a journal joins two modules)
        assert mine
        for p in mine:
            assert lo - 1e-9 <= p.z[0] and p.z[1] <= hi + 1e-9, p.name


def test_a_module_reaching_into_the_next_modules_layers_collides(tmp_path):
    """The check really sees modules meet: module 1's foot moved into module 2's band
    (on module 2's foot's layer, both legs at one phase) collides with module 2's foot
    at every sample; the error names both modules, both parts and the sample."""
    m = write(tmp_path, machine_text((str(JANSEN), 0, False), (str(JANSEN), 0, False)))
    v = verify_machine(m, BuildOptions(no_check=True))
    mach, lay = v.machine, v.layering
    layer = dict(lay.layer)
    layer["m1_foot"] = layer["m2_foot"]
    assert layer["m1_foot"] > layer["frame1"]  # past the frame plate between them
    moved = replace(lay, layer=MappingProxyType(layer),
                    pins=MappingProxyType(pin_spans(mach.linkage, layer)))
    parts = machine_parts(mach, moved)
    with pytest.raises(InterferenceError) as e:
        machine_interference(mach, v.motion, moved, parts, poses=12)
    rep = e.value.report
    feet = [c for c in rep.collisions if {c.a, c.b} == {"m1_foot", "m2_foot"}]
    assert feet and all(c.kind == "overlap" and c.volume > 100 for c in feet)
    assert {c.sample for c in feet} == set(rep.samples)  # one phase: at every sample
    text = str(e.value)
    assert text.startswith(f"{m}: parts collide: ")
    assert "module 1 (" in text and "module 2 (" in text and "at sample " in text
    assert collisions_text(mach, replace(rep, collisions=tuple(feet))).startswith(
        f"'m1_foot' (module 1 ({JANSEN}, phase 0°)) and 'm2_foot' (module 2 ({JANSEN}, "
        "phase 0°)) at sample 0 (shaft at 0.0°): overlap ")


# -- the bundled machines, built ------------------------------------------------------------------


BEEST_BUILD = "linkfab build designs/machines/strandbeest-6leg.toml -o out/strandbeest-6leg"
KLANN_BUILD = "linkfab build designs/machines/klann-4leg.toml -o out/klann-4leg"


@pytest.fixture(scope="module")
def beest_build(readme_repo, linkfab_cli):
    """The strandbeest machine built by README's own command (one run shared with
    tests/test_readme.py), as its output folder."""
    r = linkfab_cli(BEEST_BUILD)
    assert r.returncode == 0, r.stderr
    return readme_repo / "out" / "strandbeest-6leg"


@pytest.fixture(scope="module")
def klann_build(readme_repo, linkfab_cli):
    """The Klann machine built by README's own command: (its report.json, its folder)."""
    r = linkfab_cli(KLANN_BUILD)
    assert r.returncode == 0, r.stderr
    out = readme_repo / "out" / "klann-4leg"
    return json.loads((out / "report.json").read_text()), out


@pytest.fixture(scope="module")
def klann_verified():
    """The Klann machine's verified stages without the 3D check (its parts and stack)."""
    return verify_machine(KLANN, BuildOptions(no_check=True))


def test_strandbeest_report_has_the_machine_entry(beest_build):
    rep = json.loads((beest_build / "report.json").read_text())
    m = rep["machine"]
    assert (m["modules"], m["motors"], m["feet"], m["legs"]) == (3, 1, 6, 6)
    assert m["shaft"]["phases_deg"] == [0.0, 120.0, 240.0]
    assert m["shaft"]["motor"] == "n20" and m["shaft"]["motor_shaft_mm"] == 10.0
    assert m["shaft"]["needed_mm"] <= 10.0
    kinds = {}
    for p in m["shaft"]["parts"]:
        kinds.setdefault(p["kind"], []).append(p["name"])
    assert sorted(kinds["shaft-web"]) == sorted(f"m{k}_web{w}" for k in (1, 2, 3) for w in (0, 1))
    assert kinds["throw"] == ["throw-m1", "throw-m2", "throw-m3"]
    assert kinds["journal"] == ["journal-J1", "journal-J2", "journal-J3"]
    assert kinds["shaft"] == ["shaft-J0"]
    assert [s["layers"] for s in m["stack"]] == [9, 9, 9]
    assert [s["machine_layers"] for s in m["stack"]] == [[0, 8], [8, 16], [16, 24]]
    assert rep["layering"]["count"] == m["layers"] == 25
    assert [f["layer"] for f in m["frames"]] == [0, 8, 16, 24]
    assert m["stack_height_mm"] == pytest.approx(24 * 3.5 + 3.0)
    assert m["gait"]["min_feet_in_contact"] == 2  # 2 to 4 of the 6 feet down
    assert m["gait"]["stride_mm"] == pytest.approx(58.75, abs=0.01)  # the leg's own
    inter = rep["interference"]
    assert inter["ok"] and inter["poses"] == 360
    for name in ("motor", "standoff-S1-1", "clip-m1_B", "frame3", "journal-J2", "throw-m3",
                 "m3x_foot"):
        assert name in inter["parts"]
    assert any(n.startswith("head-") for n in inter["parts"])
    assert rep["design"]["sha256"] == m["sha256"] and m["sha256"]


def test_strandbeest_files_read_back(beest_build):
    import build123d as bd
    import ezdxf
    import trimesh

    rep = json.loads((beest_build / "report.json").read_text())
    parts = {p["name"]: p for p in rep["parts"]}
    assert len(parts) == rep["machine"]["parts"]
    for name, p in parts.items():  # every part as STEP and STL, its volume as reported
        for f in p["files"]:
            assert (beest_build / f).is_file(), f
        mesh = trimesh.load(beest_build / p["files"][1], force="mesh")
        assert mesh.is_watertight, name
        assert mesh.volume == pytest.approx(p["volume_mm3"], rel=0.01), name
    web = parts["m2_web0"]  # a web: the stadium around journal and throw, minus its holes
    assert web["kind"] == "shaft-web" and web["thickness"] == 3.0
    r, f = 1.55, 1.05  # the D hole: Ø3 + 0.1 shaft clearance, its flat 1 + 0.05 out
    d_hole = math.pi * r * r - (r * r * math.acos(f / r) - f * math.sqrt(r * r - f * f))
    area = math.pi * 4.0**2 + 15.0 * 8.0 - d_hole - math.pi * 1.6**2
    assert web["volume_mm3"] == pytest.approx(3 * area, abs=1e-3)  # (rounded to 1e-4)
    asm = bd.import_step(beest_build / "assembly.step")
    labels = {c.label for c in asm.children}
    assert set(parts) <= labels and "motor" in labels and "clip-m3x_B" in labels
    heads = sum(1 for x in labels if x.startswith(("head-", "nut-")))
    assert heads == rep["machine"]["hardware_solids"] == 2 * (8 * 3 + 3)  # leg pins, bolts
    flat = [n for n, p in parts.items() if p["thickness"] is not None]
    outlines = 0
    for sh in rep["layout"]:
        doc = ezdxf.readfile(beest_build / f"{sh['file']}.dxf")
        outlines += sum(1 for e in doc.modelspace() if e.dxf.layer == "OUTLINE")
    assert outlines == len(flat)
    rows = list(csv.DictReader((beest_build / "bom.csv").open()))
    hw = {r["part"]: int(r["quantity"]) for r in rows if r["description"] == "purchased"}
    assert hw["motor: N20 micro gearmotor (12 mm gearbox)"] == 1
    assert sum(q for k, q in hw.items() if k.startswith("motor")) == 1  # one motor
    assert hw["Ø3 x 20.5 mm steel dowel pin ISO 8734"] == 3  # the throws
    assert sum(q for k, q in hw.items() if k.startswith("standoff tube")) == 9
    assert sum(q for k, q in hw.items() if "D-shaft" in k) == 3  # the journals
    frames = [r for r in rows if r["kind"] == "frame"]
    assert len(frames) == 4


def test_frame_plates_enclose_pivots_journal_standoffs_and_motor_mount(beest_build):
    import build123d as bd

    v = load_machine(BEEST)
    f0 = bd.import_step(beest_build / "parts" / "frame0.step")
    bb = f0.bounding_box()
    pts = [v.axis, *v.standoffs.values(), (-38.0, -7.8), (38.0, -7.8), (-4.5, 0), (4.5, 0)]
    for x, y in pts:
        assert bb.min.X < x < bb.max.X and bb.min.Y < y < bb.max.Y
    # the motor's two M1.6 holes and the journal's bearing in frame0, none in frame1
    holes0 = [e for e in f0.edges() if e.geom_type == bd.GeomType.CIRCLE]
    f1 = bd.import_step(beest_build / "parts" / "frame1.step")
    holes1 = [e for e in f1.edges() if e.geom_type == bd.GeomType.CIRCLE]
    radii0 = sorted({round(e.radius, 3) for e in holes0})
    radii1 = sorted({round(e.radius, 3) for e in holes1})
    assert 0.9 in radii0 and 0.9 not in radii1  # (1.6 + 0.2) / 2


def test_klann_walker_builds(klann_build):
    rep, out = klann_build
    m = rep["machine"]
    assert (m["modules"], m["motors"], m["feet"], m["legs"]) == (4, 1, 4, 4)
    assert m["shaft"]["phases_deg"] == [0.0, 180.0, 90.0, 270.0]
    assert [s["layers"] for s in m["stack"]] == [9, 9, 9, 9]
    assert m["layers"] == 33 and rep["interference"]["ok"]
    assert m["post_side"] == "above"  # below, web0 would be 17 mm up the 10 mm shaft
    assert m["shaft"]["needed_mm"] == pytest.approx(6.5)
    assert (out / "assembly.step").is_file() and (out / "bom.csv").is_file()
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert on_disk == set(rep["files"]) | {"report.json"}


def test_a_refused_machine_leaves_an_earlier_build(tmp_path, capsys, klann_build):
    _, out = klann_build
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    bad = write(tmp_path, machine_text((str(JANSEN), 0, False),
                                       extra='[drive]\nmotor = "n20"\n[fabrication]\n'
                                             'thickness = 6.0\n'))
    rc, err = run(tmp_path, capsys, bad, out)
    assert rc == 1 and "too short" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert not leftovers(out.parent, out.name)


def test_webs_lock_the_modules_to_the_shaft_at_their_phases(klann_verified):
    v = klann_verified
    lk = v.machine.linkage
    webs = [p for p in v.parts if p.kind == "shaft-web"]
    assert len(webs) == 8
    flats = {round(h.flat_angle, 12) for p in webs for h in p.profile.holes if h.kind == "shaft"}
    assert len(flats) == 1  # one straight D through every web: the journals are alike
    flat = flats.pop()
    for p in webs:
        mod = v.machine.module_of(p.component)
        j, a = lk.components[p.component].joints
        d = lk.initial[lk.joint_index(a)] - lk.initial[lk.joint_index(j)]
        arm = math.degrees(math.atan2(d[1], d[0]) - flat) % 360
        # module 1's arm is on the flat; every other one leads it by its phase
        assert (arm - mod.phase + 180) % 360 - 180 == pytest.approx(0, abs=1e-9)
        shaft = next(h for h in p.profile.holes if h.kind == "shaft")
        assert (shaft.diameter, shaft.flat) == pytest.approx((3.1, 1.05))  # N20 + 0.1
    for p in v.parts:  # the crankshaft's rods: the N20's own D profile, keyed
        if p.kind in ("journal", "shaft"):
            area = p.volume / p.length
            r, f = 1.5, 1.0
            assert area == pytest.approx(
                math.pi * r * r - (r * r * math.acos(f / r) - f * math.sqrt(r * r - f * f)))


def test_a_batch_builds_designs_and_machines(tmp_path, capsys):
    m = write(tmp_path, machine_text((str(JANSEN), 0, True)), "pair.toml")
    out = tmp_path / "out"
    rc = main(["build", str(ROOT / "tests" / "fixtures" / "build-fourbar.toml"), str(m), "-o",
               str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert (out / "build-fourbar" / "report.json").is_file()
    rep = json.loads((out / "pair" / "report.json").read_text())
    assert rep["machine"]["modules"] == 1 and rep["machine"]["legs"] == 2
    assert rep["machine"]["stack"][0]["layers"] == 9
    assert "machine " + str(m) + ": built into" in text


def test_a_single_linkage_between_two_frame_plates():
    """designs/machines/crank-rocker-frame.toml: the crank-rocker as a one-module machine
    has a plate on each face of its stack, tied by standoffs through both, and its rocker
    pivot is an axle carried by both plates (nothing passes over O4); the 3D check
    passes with the axle, the standoffs and the motor."""
    v = verify_machine(DESIGNS / "machines" / "crank-rocker-frame.toml")
    ps = {p.name: p for p in v.parts}
    f0, f1 = ps["frame0"], ps["frame1"]
    assert f0.z[1] < f1.z[0]  # the plates on both faces of the module's layers
    legs = [p for p in v.parts if p.flat and p.component and p.component.startswith("m1_")
            and p.kind != "shaft-web"]
    assert all(f0.z[1] <= p.z[0] and p.z[1] <= f1.z[0] for p in legs)
    axle = ps["pin-axle_O4"]
    assert axle.z[0] <= f0.z[0] + 1e-9 and axle.z[1] >= f1.z[1] - 1e-9  # through both
    lk = v.machine.linkage
    at = lk.initial[lk.joint_index("axle_O4")]
    for plate in (f0, f1):  # with its hole in each plate
        assert any(np.hypot(*(np.asarray(h.center) - at)) < 1e-9 for h in plate.profile.holes)
    standoffs = [p for p in v.parts if p.name.startswith("standoff-")]
    assert len(standoffs) >= 2
    assert all(f0.z[1] <= s.z[0] + 1e-9 and s.z[1] <= f1.z[0] + 1e-9 for s in standoffs)
    assert v.interference.ok and "motor" in v.interference.parts
