"""`linkfab simulate`: summary, outputs re-read, exit codes, no traceback, light imports."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
JANSEN = ROOT / "designs" / "jansen-leg.toml"
LOCKUP = ROOT / "tests" / "fixtures" / "fourbar-lockup.toml"


def test_summary_and_files(tmp_path, capsys):
    js, cs, png = tmp_path / "m.json", tmp_path / "m.csv", tmp_path / "m.png"
    rc = main(["simulate", str(JANSEN), "--samples", "90", "--json", str(js), "--csv", str(cs),
               "--plot", str(png)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "cycle: complete" in out and "joints: 8" in out and "3 triangle" in out
    assert "trace G:" in out and "stride" in out and "min margin" in out
    lk = linkfab.load(JANSEN)
    m = linkfab.simulate(lk, samples=90)
    data = json.loads(js.read_text())
    assert data["joint_names"] == list(lk.joint_names)
    np.testing.assert_allclose(np.array(data["positions"]["G"]), m.joint("G"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.radians(data["angles_deg"]), m.angles, atol=1e-12)
    assert data["summary"]["complete"] is True
    g = m.joint("G")
    bbox = data["summary"]["traces"][0]["bbox"]
    np.testing.assert_allclose(bbox["min"], g.min(axis=0))
    rows = list(csv.DictReader(cs.open()))
    assert len(rows) == 90
    np.testing.assert_allclose([float(r["G_x"]) for r in rows], g[:, 0], atol=1e-12)
    np.testing.assert_allclose([float(r["margin"]) for r in rows], m.margin, atol=1e-12)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_lockup_exit_1(tmp_path, capsys):
    js = tmp_path / "m.json"
    rc = main(["simulate", str(LOCKUP), "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 1
    assert "LOCKS UP at sample 136" in out and "cannot place C" in out
    data = json.loads(js.read_text())
    assert data["valid"][136] is False and data["positions"]["C"][136] == [None, None]


def test_bad_input_exit_2_no_traceback(tmp_path):
    bad = ROOT / "tests" / "fixtures" / "bad-undefined-joint.toml"
    r = subprocess.run([sys.executable, "-m", "linkfab.cli", "simulate", str(bad), "--json",
                        str(tmp_path / "x.json")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "undefined joint 'X'" in r.stderr
    assert str(bad) in r.stderr
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("args", [["simulate"], ["simulate", "x.toml", "--samples", "0"], ["frobnicate"], []])
def test_usage_errors_exit_2(args):
    with pytest.raises(SystemExit) as e:
        rc = main(args)
        raise SystemExit(rc)
    assert e.value.code == 2


def test_missing_output_folder_is_user_error(capsys):
    rc = main(["simulate", str(JANSEN), "--json", "/nonexistent-dir/m.json"])
    assert rc == 2
    assert "does not exist" in capsys.readouterr().err


def test_simulate_does_not_import_cad_libraries():
    code = (
        "import sys; from linkfab.cli.main import main; rc = main(['simulate', %r]);"
        "bad = [m for m in ('build123d', 'trimesh', 'manifold3d', 'OCP', 'matplotlib') if m in sys.modules];"
        "print(bad); sys.exit(rc or (1 if bad else 0))" % str(JANSEN)
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_outputs_checked_before_any_work(tmp_path, capsys):
    js = tmp_path / "m.json"
    rc = main(["simulate", str(JANSEN), "--json", str(js), "--plot", str(tmp_path / "no" / "x.png")])
    assert rc == 2 and not js.exists()
    assert "folder" in capsys.readouterr().err
    assert main(["simulate", str(JANSEN), "--csv", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert main(["simulate", str(JANSEN), "--plot", str(tmp_path / "x.pdf")]) == 2
    assert ".png" in capsys.readouterr().err


def test_output_files_get_usual_permissions(tmp_path):
    import os

    js = tmp_path / "m.json"
    assert main(["simulate", str(JANSEN), "--json", str(js)]) == 0
    mask = os.umask(0)
    os.umask(mask)
    assert js.stat().st_mode & 0o777 == 0o666 & ~mask


def test_samples_refused_on_explicit_profile(capsys):
    peau = ROOT / "designs" / "peaucellier-lipkin.toml"
    assert main(["simulate", str(peau), "--samples", "100"]) == 2
    assert "explicit [motion] angles profile" in capsys.readouterr().err


def test_lockup_also_on_stderr(capsys):
    assert main(["simulate", str(LOCKUP)]) == 1
    err = capsys.readouterr().err
    assert "locks up at sample 136" in err and "C" in err
