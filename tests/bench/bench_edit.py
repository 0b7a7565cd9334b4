"""Benchmark `linkfab edit`: the same edits with the analytic Jacobian (the exact state
derivatives of `simulate(derivatives=True)`) and with finite-difference Jacobians, and the
time of one Gauss–Newton iteration on the Jansen leg at 360 samples.

Run:  python tests/bench/bench_edit.py [--repeat N]

Peers, all with the editor's Levenberg–Marquardt solver and the same continuation:
  analytic     one simulate with derivatives per Jacobian
  2-point      forward differences as scipy's "2-point": one simulate per variable and
               one for the base point, each design separately
  batched-fd   the same forward differences, all V + 1 designs in ONE batched simulate
               (linkfab evaluates designs along leading batch dimensions)
Reported: wall time of the whole edit (best of N), simulate calls (without
derivatives: "evaluations") and Jacobians,
the result's goal values, and the ratios FD / analytic; then one Jacobian alone, and one
Gauss–Newton iteration (`EditProblem.step`: residuals, exact Jacobian, damped normal
equations, a line search over 6 step lengths in one batched simulate). Timings are wall
clock on whatever else the machine is doing: run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import linkfab
from linkfab.editing.editor import EditProblem, edit, one_blas_thread, read_spec, spec_from_dict

JANSEN = ROOT / "designs" / "jansen-leg.toml"
FIX = ROOT / "tests" / "fixtures"


def perturbed(lk, amp=2.0, seed=1):
    free = [lk.joint_index(j) for j in "ACDEFG"]
    ang = np.random.default_rng(seed).uniform(0, 2 * np.pi, len(free))
    x = lk.initial.copy()
    x[free] += amp * np.c_[np.cos(ang), np.sin(ang)]
    return lk.replace(initial=x)


def cases(lk):
    foot = linkfab.simulate(lk).joint("G")
    rec = {"target": [{"joint": "G", "points": foot.tolist(), "samples": list(range(len(foot)))}]}
    yield "recover foot path (12 vars)", perturbed(lk), spec_from_dict(rec), foot
    yield "enclosure shrink 0.85 (16 vars)", lk, read_spec(FIX / "edit-shrink.toml"), foot


def best_time(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def worst_goal(res) -> str:
    parts = [f"{t.name}={t.value:.4g}" for t in res.after.terms if t.goal]
    return ("met " if res.met else "UNMET ") + ", ".join(parts)


def bench_edits(repeat: int) -> list[float]:
    lk = linkfab.load(JANSEN)
    ratios = []
    for name, design, spec, foot in cases(lk):
        print(f"\n== {name}")
        rows = {}
        for mode in ("analytic", "2-point", "batched-fd"):
            t, res = best_time(partial(edit, design, spec, jacobian=mode), repeat)
            rows[mode] = t
            g = linkfab.simulate(res.linkage).joint("G")
            dev = float(np.max(np.linalg.norm(g - foot, axis=-1)))
            print(
                f"  {mode:<11} {t * 1e3:9.1f} ms  {res.evaluations:4d} evaluations "
                f"{res.iterations:4d} Jacobians  foot dev {dev:.2e} mm  {worst_goal(res)}"
            )
        r1, r2 = rows["2-point"] / rows["analytic"], rows["batched-fd"] / rows["analytic"]
        ratios.append(r1)
        print(f"  ratio 2-point / analytic = {r1:.2f}x   batched-fd / analytic = {r2:.2f}x")
    return ratios


def bench_jacobians(repeat: int) -> None:
    """The Jacobian alone at one design: analytic vs the two FD peers."""
    lk = linkfab.load(JANSEN)
    print("\n== one Jacobian at the Jansen leg (360 samples)")
    for name, design, spec, _ in cases(lk):
        pb = EditProblem(design, spec)
        z = pb.z_original
        xb = pb.design(z)
        ta = _median(partial(pb.evaluate, z), repeat * 20)
        tf = _median(partial(pb.fd_jacobian, z, central=False, batched=False), repeat * 5)
        tb = _median(partial(pb.fd_jacobian, z, central=False, batched=True), repeat * 5)
        ts = _median(partial(linkfab.simulate, design, initial=xb), repeat * 20)
        td = _median(partial(linkfab.simulate, design, initial=xb, derivatives=True), repeat * 20)
        print(f"  {name}: V={pb.V} R={pb.R}")
        print(
            f"    simulate {ts * 1e3:.3f} ms, with derivatives {td * 1e3:.3f} ms ({td / ts:.1f}x)"
        )
        print(
            f"    analytic r+J {ta * 1e3:.3f} ms | FD one-by-one {tf * 1e3:.3f} ms ({tf / ta:.1f}x)"
            f" | FD batched {tb * 1e3:.3f} ms ({tb / ta:.1f}x)"
        )


def bench_iteration(repeat: int) -> float:
    """One Gauss–Newton (LM) iteration: residuals + exact Jacobian, the damped normal
    equations, and a batched line search over 6 step lengths (EditProblem.step)."""
    lk = linkfab.load(JANSEN)
    print("\n== one Gauss-Newton iteration, Jansen leg, 360 samples")
    worst = 0.0
    for name, design, spec, _ in cases(lk):
        pb = EditProblem(design, spec)
        z = pb.z_original.copy()
        pb.step(z)  # warm up
        times = []
        for _ in range(repeat * 50):
            t = time.perf_counter()
            pb.step(z)
            times.append(time.perf_counter() - t)
        med, best = statistics.median(times), min(times)
        worst = max(worst, med)
        print(
            f"  {name}: median {med * 1e3:.2f} ms, best {best * 1e3:.2f} ms "
            f"(target < 10 ms: {'ok' if med < 0.010 else 'MISSED'})"
        )
    return worst


def _median(fn, n):
    fn()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per timing (best / median)")
    args = ap.parse_args()
    ratios = bench_edits(args.repeat)  # edit() limits BLAS to one thread itself
    with one_blas_thread():  # as an interactive editor would hold it
        bench_jacobians(args.repeat)
        it = bench_iteration(args.repeat)
    print("\n== summary")
    print(
        "  whole edit, 2-point FD / analytic: "
        + ", ".join(f"{r:.2f}x" for r in ratios)
        + f"  (target >= 10x: {'ok' if min(ratios) >= 10 else 'MISSED'})"
    )
    print(
        f"  one GN iteration: {it * 1e3:.2f} ms (target < 10 ms: {'ok' if it < 0.010 else 'MISSED'})"
    )


if __name__ == "__main__":
    main()
