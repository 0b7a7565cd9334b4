"""Nothing falsely verified, and absurd values refused by name: one-sample cycles, huge
phases, fractional speeds, overflowing numbers, deep TOML, long names, extreme sizes."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.cli.main import main
from linkfab.errors import LockupError

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures"
LOCKUP = (FIX / "fourbar-lockup.toml").read_text()  # locks at 135.95°
CROSSING = (FIX / "layers-crossing.toml").read_text()
JANSEN = (ROOT / "designs" / "jansen-leg.toml").read_text()
FOURBAR = (FIX / "build-fourbar.toml").read_text()


def _write(tmp_path: Path, text: str, name: str = "d.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _samples(text: str, n: int) -> str:
    if re.search(r"^samples = \d+", text, flags=re.M):
        return re.sub(r"^samples = \d+", f"samples = {n}", text, flags=re.M)
    return text + f"\n[motion]\nsamples = {n}\n"


def _run(capsys, *args) -> tuple[int, str]:
    rc = main([str(a) for a in args])
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("linkfab:") <= 1
    return rc, err


# -- 2. "verified" when nothing was ------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_a_cycle_that_locks_between_few_samples_is_refused(tmp_path, capsys, n):
    d = _write(tmp_path, _samples(LOCKUP, n))
    rc, err = _run(capsys, "build", d, "-o", tmp_path / "out")
    assert rc == 1 and "locks up" in err and "joint 'C'" in err
    assert not (tmp_path / "out").exists()
    if n == 1:  # found in the whole turn from the only sample back to itself
        assert "in the turn from sample 0 back to itself (motor angle 136.000°)" in err


def test_the_layering_checks_the_whole_turn_of_one_sample(tmp_path, capsys):
    text = _samples(CROSSING, 1)
    for c in ("crank1", "crank2"):
        text = text.replace(f'[components.{c}]\njoints = ["O{c[-1]}", "A{c[-1]}"]',
                            f'[components.{c}]\njoints = ["O{c[-1]}", "A{c[-1]}"]\nlayer = 1')
    d = _write(tmp_path, text)
    rc, err = _run(capsys, "build", d, "-o", tmp_path / "out")
    assert rc == 1 and "'crank1' and 'crank2' meet" in err
    assert not (tmp_path / "out").exists()
    lk = linkfab.load(d)
    assert linkfab.simulate(lk).closing == pytest.approx(2 * math.pi)


def test_a_one_angle_profile_is_refused(tmp_path, capsys):
    d = _write(tmp_path, re.sub(r"^samples = \d+", "angles = [0.0]", _samples(LOCKUP, 360),
                                flags=re.M))
    rc, err = _run(capsys, "simulate", d)
    assert rc == 2 and "'angles' lists one angle" in err


@pytest.mark.parametrize("phase", [1e20, -7.5e13, 3600.0 + 30.0])
def test_a_phase_gives_the_motion_of_its_reduced_value(phase):
    text = JANSEN.replace('drives = "crank"', f'drives = "crank"\nphase = {phase!r}')
    reduced = JANSEN.replace('drives = "crank"', f'drives = "crank"\nphase = '
                                                  f'{math.fmod(phase, 360.0)!r}')
    a = linkfab.simulate(linkfab.loads(text), strict=False)
    b = linkfab.simulate(linkfab.loads(reduced), strict=False)
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-9)
    assert np.ptp(a.joint("A")[:, 0]) > 20  # the crank does turn: the poses differ


@pytest.mark.parametrize("speed", ["0.5", "1e-9", "2.25"])
def test_a_uniform_cycle_needs_whole_turns(tmp_path, capsys, speed):
    d = _write(tmp_path, JANSEN.replace('drives = "crank"', f'drives = "crank"\nspeed = {speed}'))
    rc, err = _run(capsys, "simulate", d)
    assert rc == 2 and "motor #1 on 'O'" in err and "whole number of turns" in err
    with pytest.raises(linkfab.DesignError, match="whole number of turns"):
        linkfab.simulate(linkfab.loads(JANSEN.replace('drives = "crank"', 'drives = "crank"\n'
                                                      'speed = 0.5\n').replace(
            "samples = 360", "angles = [0.0, 90.0, 180.0]")), samples=12)


def test_an_overflowing_coordinate_is_refused_naming_the_joint(tmp_path, capsys):
    d = _write(tmp_path, JANSEN.replace("A = [15.000000", "A = [1e308"))
    rc, err = _run(capsys, "simulate", d)
    assert rc == 2 and "joint 'A'" in err and "outside" in err
    lk = linkfab.loads(JANSEN)
    bad = lk.initial.copy()
    bad[lk.joint_index("C"), 1] = 1e300
    with pytest.raises(linkfab.DesignError, match="joint 'C'"):
        linkfab.simulate(lk, initial=bad)


# -- 3. one line and exit 2, never a traceback -------------------------------------------

_ABSURD = {
    "huge integer": ("A = [15.000000", "A = [1" + "0" * 400, "too large"),
    "2^63 samples": ("samples = 360", "samples = 9223372036854775807", "samples"),
    "251-character joint": ("A = [15.000000", "A" * 251 + " = [15.000000", "characters"),
    "300-character component": ("[components.crank]", f"[components.{'c' * 300}]",
                                "characters"),
    "empty component": ("[components.crank]", '[components.""]', "not blank"),
    "thin sheet": ("[fabrication]", "[fabrication]\nthickness = 1e-9", "thickness"),
    "thick sheet": ("[fabrication]", "[fabrication]\nthickness = 1e308", "thickness"),
    "huge gap": ("[fabrication]", "[fabrication]\nlayer_gap = 1e308", "layer_gap"),
    "huge speed": ('drives = "crank"', 'drives = "crank"\nspeed = 1e9', "speed"),
    "huge angle": ("samples = 360", "angles = [0.0, 1e300]", "angles[1]"),
    "long title": ('name = "', 'name = "' + "x" * 300, "'name'"),
}


@pytest.mark.parametrize("case", sorted(_ABSURD))
def test_absurd_values_are_refused_by_name(tmp_path, capsys, case):
    old, new, key = _ABSURD[case]
    text = JANSEN
    if old not in text:
        text += f"\n{old}\n"
    d = _write(tmp_path, text.replace(old, new, 1))
    for cmd in (["simulate", d], ["build", d, "-o", tmp_path / "out"]):
        rc, err = _run(capsys, *cmd)
        assert rc == 2 and key in err and err.startswith(f"linkfab: error: {d}"), err
    assert not (tmp_path / "out").exists()


def test_toml_nested_1000_deep_is_refused(tmp_path, capsys):
    d = _write(tmp_path, JANSEN + "\nx = " + "[" * 1000 + "]" * 1000 + "\n")
    rc, err = _run(capsys, "simulate", d)
    assert rc == 2 and "nested too deeply" in err or "unknown key 'x'" in err


def test_dev_zero_is_refused_without_reading_it_all(capsys):
    rc, err = _run(capsys, "simulate", "/dev/zero")
    assert rc == 2 and "larger than 16 MB" in err


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + JANSEN.encode())
    assert linkfab.load(p) == linkfab.loads(JANSEN)


def test_a_jansen_leg_scaled_100x_builds(tmp_path):
    def scale(m):
        return f"[{float(m.group(1)) * 100!r}, {float(m.group(2)) * 100!r}]"

    big = re.sub(r"\[\s*(-?[\d.]+)\s*,\s*(-?[\d.]+)\s*\]", scale, JANSEN)
    d = _write(tmp_path, big)
    res = linkfab.build(d, tmp_path / "out", sheet="20000x20000", no_check=True,
                        progress=False)
    assert res.layering.count == 5 and (tmp_path / "out" / "parts" / "ground.step").is_file()


def test_a_lock_up_is_still_a_lockup_error():
    lk = linkfab.loads(_samples(LOCKUP, 1))
    with pytest.raises(LockupError) as e:
        linkfab.check_cycle(lk, linkfab.simulate(lk))
    assert e.value.joint == "C" and math.degrees(e.value.angle) == pytest.approx(136.0)


def test_the_cli_refuses_absurd_samples_options(capsys):
    rc, err = _run(capsys, "simulate", FIX / "build-fourbar.toml", "--samples", str(2**63))
    assert rc == 2 and "at most" in err
    r = subprocess.run([sys.executable, "-m", "linkfab.cli", "simulate",
                        str(FIX / "build-fourbar.toml"), "--samples", "0"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
