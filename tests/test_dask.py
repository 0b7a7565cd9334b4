"""The engine on a 2-worker Dask LocalCluster (processes): a batch with one broken design
among good ones, a sweep whose results equal the single-process run bit for bit, and a
worker killed mid-sweep (its chunk runs again; nothing is lost)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

import linkfab
import linkfab.pipeline.batch as B
from linkfab.synthesis.engine import Engine
from linkfab.synthesis.spec import bind, sweep_from_dict
from linkfab.synthesis.sweep import run_sweep, screen_all

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures"
JANSEN = ROOT / "designs" / "jansen-leg.toml"
SPEC = {"sweep": {"count": 6000, "seed": 9, "chunk": 500, "keep": 2, "margin": 0.02},
        "vary": [{"joint": "C", "dx": [-3, 3], "dy": [-3, 3]},
                 {"joint": "E", "dx": [-3, 3], "dy": [-3, 3]}],
        "objective": [{"kind": "stride", "joint": "G"},
                      {"kind": "curve", "joint": "G", "closed": False,
                       "points": [[-70.0, -92.0], [-40.0, -92.0], [-10.0, -92.0]]}]}


def test_a_batch_with_one_broken_design_builds_the_others(tmp_path):
    items = B.build_many([FIX / "build-fourbar.toml", FIX / "build-bad.toml",
                          FIX / "build-fourbar-fdm.toml"], tmp_path / "out", jobs=2,
                         no_check=True, progress=False)
    assert [i.status for i in items] == ["ok", "failed", "ok"]
    assert "build-bad.toml" in items[1].reason and "'Z'" in items[1].reason
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "batch.log", "build-fourbar", "build-fourbar-fdm"]
    assert items[0].layers >= 1 and items[2].parts >= 4
    assert "2 of 3 designs built" in (tmp_path / "out" / "batch.log").read_text()


def test_a_sweep_on_two_workers_equals_the_single_process_run(tmp_path):
    leg = linkfab.load(JANSEN)
    spec = sweep_from_dict(SPEC)
    one = run_sweep(leg, spec, tmp_path / "one", progress=False)
    two = run_sweep(leg, spec, tmp_path / "two", jobs=2, progress=False)
    for rel in ["variants.csv", *(b[0] for b in one.best)]:
        assert (tmp_path / "one" / rel).read_bytes() == (tmp_path / "two" / rel).read_bytes()
    assert one.files == two.files and one.screened.kept == two.screened.kept > 1000
    assert np.array_equal(one.screened.objectives, two.screened.objectives)


def test_a_worker_killed_mid_sweep_loses_nothing(tmp_path):
    leg = linkfab.load(JANSEN)
    spec = sweep_from_dict({**SPEC, "sweep": {**SPEC["sweep"], "count": 12000}})
    bound = bind(spec, leg)
    with Engine(1) as local:
        ref = screen_all(bound, local)
    killed = []
    with Engine(2, label="sweep", progress=False) as eng:
        deadline = time.monotonic() + 30
        while len(eng.pids()) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        first = eng.pids()
        run = eng.run

        def run_and_kill(fn, tasks, on_result, *args, **kw):
            def on_first(i, res):  # the other worker is in a chunk now: kill it
                if not killed:
                    os.kill(first[0], signal.SIGKILL)
                    killed.append(first[0])
                on_result(i, res)

            return run(fn, tasks, on_first, *args, **kw)

        eng.run = run_and_kill
        got = screen_all(bound, eng)
        after = eng.pids()
    assert killed and killed[0] not in after and len(after) == 2  # Dask started another
    assert got.failed == () and got.evaluated == 12000
    for name in ("index", "values", "objectives", "score", "margin"):
        assert np.array_equal(getattr(got, name), getattr(ref, name)), name
