"""Cycle check: complete cycles pass; lock-ups and near-singular cycles are refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import linkfab
from linkfab.errors import LockupError, MarginError
from linkfab.kinematics.cycle import DEFAULT_MIN_MARGIN, check_cycle

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = sorted((ROOT / "designs").glob("*.toml"))


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.stem)
def test_bundled_designs_pass(path):
    lk = linkfab.load(path)
    s = check_cycle(lk, linkfab.simulate(lk))
    assert s["complete"] and s["min_margin"]["value"] >= DEFAULT_MIN_MARGIN


def test_margin_error_names_sample_and_joint():
    lk = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    m = linkfab.simulate(lk)
    # independent: D is placed from A and B; its margin is 1 - |cos| of the angle at A
    A, B, D = m.joint("A"), m.joint("B"), m.joint("D")
    u, v = B - A, D - A
    t = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
    i = int(np.argmin(1 - np.abs(t)))
    assert np.isclose(1 - abs(t[i]), m.margin.min(), atol=1e-12)
    with pytest.raises(MarginError) as e:
        check_cycle(lk, m, min_margin=0.05)
    assert (e.value.sample, e.value.joint) == (i, "D")
    assert e.value.margin == pytest.approx(1 - abs(t[i]))
    assert f"sample {i}" in str(e.value) and "'D'" in str(e.value)


def test_lockup_reported():
    lk = linkfab.load(ROOT / "tests" / "fixtures" / "fourbar-lockup.toml")
    m = linkfab.simulate(lk, strict=False)
    with pytest.raises(LockupError) as e:
        check_cycle(lk, m)
    assert (e.value.sample, e.value.joint) == (136, "C")
