"""Benchmark: `linkfab edit` recovering the Jansen leg's foot path from perturbed lengths.

Five seeded starts (`jansen_perturbed` in tests/test_edit.py: the 11 link lengths and the
frame pivot B scaled by factors from [0.95, 1.05], the leg re-assembled on its branch) and
one edit each: a [[target]] for G at all 360 samples of the holy-numbers path, tolerance
0.01 mm, with [limits] free = A..G (B must move back: the original is the exact solution).

Measured in the same run, from the same starts:
  edit    `linkfab.edit` over the 14 coordinates of A..G (analytic Jacobians, barrier,
          continuation); it stops one step past the first design that meets every goal
          (each point within 0.01 mm); reported: time, simulates and simulates with derivatives until
          a design within a mean of 0.01 mm (the clock is read at each simulate, so it
          counts the set-up), and the whole edit
  pylk    plain scipy `least_squares` (trf, forward differences) over pylinkage's
          simulation (`step_fast`) of the leg's 11 lengths and B (13 parameters; one
          Jacobian = 13 more simulations): the issue's peer; time, evaluations and
          Jacobians until the mean distance first reaches 0.01 mm
  peer    the same least squares on G(x̄) − target from linkfab's own `simulate`, over
          the editor's 14 coordinates (one simulate per variable, like scipy's "2-point")
Then the same starts with the default free joints (B fixed on the frame): no exact
solution exists over the other joints, both solvers stop at the same mean distance, and
the editor says what stopped it.

The editor (issue #15): Levenberg–Marquardt with the exact Jacobian, 4 dampings at once
over the joint coordinates and over the link lengths (`linkfab.editing.coords`), the 8
trial designs in one batched simulate, then one simulate with derivatives at the best;
∂x/∂z read lazily for the target joint's rows only, the margin derivatives formed only
near the floor, the reference motion reused at the start, a least damped step that
its model predicted well tried alone next (one simulate), and a stop one step past the
first design that meets every goal. Before (scipy's trust-region least squares):
0.019–0.099 s to 0.01 mm, up to 33 simulates + 26 with derivatives (seed 6), against
0.011–0.030 s for the pylinkage peer.

What stopped the recovery short (issue #15, item 0), measured before the fix: with the
default free joints the frame pivot B, on the fixed frame, may not move, so the exact
solution (B back at (-38, -7.8)) is outside the variables. The editor ended at 0.43,
0.038, 0.30, 0.20, 0.055 mm mean distance (seeds 0, 1, 6, 8, 12) in three rounds: a
true minimum over the free joints (plain least squares over the same 12 coordinates,
without barrier or regularization, stops at the same distances), not the barrier, the
regularization, step rejection or the tolerances. With B free every start reaches
0.01 mm.

Run:  python tests/bench/bench_edit_recovery.py [--repeat N]
Timings are wall clock (best of N): run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Self

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "bench"))

from test_edit import RECOVERY_SEEDS, jansen_perturbed

import linkfab
from linkfab.editing.editor import EditProblem, edit, one_blas_thread

GOAL = 0.01  # mm
FREE = "ABCDEFG"


def mean_distance(lk: linkfab.Linkage, foot: np.ndarray) -> float:
    g = linkfab.simulate(lk, strict=False).joint("G")
    return float(np.mean(np.linalg.norm(g - foot, axis=-1)))


class Clock:
    """Counts the simulates of `EditProblem` (with derivatives: Jacobians) while it is
    installed, and notes the time and counts when a simulated design's foot first comes
    within GOAL (mean distance) of the target."""

    def __init__(self, foot: np.ndarray):
        self.foot, self.original = foot, EditProblem.simulate

    def __enter__(self) -> Self:
        self.evaluations = self.jacobians = 0
        self.reached = None
        self.t0 = time.perf_counter()
        clock = self

        def simulate(pb, z, derivatives=False):
            m = clock.original(pb, z, derivatives)
            if derivatives:
                clock.jacobians += 1
            else:
                clock.evaluations += 1
            g = m.positions[..., :, pb.linkage.joint_index("G"), :]
            mean = np.nanmin(np.mean(np.linalg.norm(g - clock.foot, axis=-1), axis=-1))
            if clock.reached is None and mean <= GOAL:
                t = time.perf_counter() - clock.t0
                clock.reached = (t, clock.evaluations, clock.jacobians)
            return m

        EditProblem.simulate = simulate
        return self

    def __exit__(self, *exc) -> None:
        EditProblem.simulate = self.original


def run_edit(start, foot, free, repeat: int) -> dict:
    """The edit of `start` back onto `foot`; time etc. to GOAL (best of `repeat`)."""
    spec = {"target": [{"joint": "G", "points": foot.tolist(), "samples": list(range(len(foot)))}]}
    if free:
        spec["limits"] = {"free": list(free)}
    runs = []
    for _ in range(repeat):
        with Clock(foot) as clock:
            res = edit(start, spec)
            total = time.perf_counter() - clock.t0
        t, ev, jv = clock.reached or (np.nan, clock.evaluations, clock.jacobians)
        runs.append({"time": t, "total": total, "evaluations": ev, "jacobians": jv})
    best = min(runs, key=lambda r: r["time"] if np.isfinite(r["time"]) else r["total"])
    mean = mean_distance(res.linkage, foot)
    return {**best, "mean": mean, "met": res.met, "message": res.message, "result": res}


class Peer:
    """Least squares on G's path over x̄ of `free`, forward differences, counting."""

    def __init__(self, start, foot, free):
        self.lk, self.foot = start, foot
        self.cols = [start.joint_index(j) for j in free]
        self.g = start.joint_index("G")

    def residual(self, z: np.ndarray) -> np.ndarray:
        x = np.array(self.lk.initial)
        x[self.cols] = z.reshape(-1, 2)
        m = linkfab.simulate(self.lk, initial=x, strict=False)
        e = m.positions[:, self.g, :] - self.foot
        return np.where(np.isfinite(e), e, 1e3).reshape(-1)  # a broken design: far off

    def fun(self, z: np.ndarray) -> np.ndarray:
        r = self.residual(z)
        self.last = (z.copy(), r)  # scipy asks for the Jacobian where it evaluated last
        self.evaluations += 1
        mean = float(np.mean(np.linalg.norm(r.reshape(-1, 2), axis=-1)))
        self.best = min(self.best, mean)
        if self.reached is None and mean <= GOAL:
            self.reached = (time.perf_counter() - self.t0, self.evaluations, self.jacobians)
        return r

    def jac(self, z: np.ndarray) -> np.ndarray:
        self.jacobians += 1
        r0 = self.last[1] if np.array_equal(z, self.last[0]) else self.residual(z)
        h = np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(z))
        cols = []
        for v in range(len(z)):
            dz = np.zeros_like(z)
            dz[v] = h[v]
            cols.append((self.residual(z + dz) - r0) / h[v])
        return np.stack(cols, axis=-1)

    def run(self) -> dict:
        self.evaluations = self.jacobians = 0
        self.best, self.reached = np.inf, None
        z0 = np.array(self.lk.initial)[self.cols].reshape(-1)
        self.t0 = time.perf_counter()
        sol = least_squares(self.fun, z0, jac=self.jac, method="trf", max_nfev=500)
        total = time.perf_counter() - self.t0
        t, ev, jv = self.reached if self.reached else (np.nan, sol.nfev, sol.njev)
        return {"time": t, "total": total, "evaluations": ev, "jacobians": jv, "mean": self.best}


def best_peer(peer: Peer, repeat: int) -> dict:
    runs = [peer.run() for _ in range(repeat)]
    return min(runs, key=lambda r: r["time"] if np.isfinite(r["time"]) else r["total"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N timings (default 3)")
    args = ap.parse_args()
    leg = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    foot = linkfab.simulate(leg).joint("G")
    starts = [jansen_perturbed(leg, s) for s in RECOVERY_SEEDS]
    edit(starts[0], {"target": [{"joint": "G", "points": [[0.0, 0.0]]}]})  # warm up imports
    try:
        from bench_synthesis import PeerJansen

        pylk = PeerJansen(foot)
    except ImportError:
        pylk = None
        print("pylinkage: not installed (pip install -e '.[bench]'), its peer not measured")
    print(f"Jansen leg, target: G at all {len(foot)} samples, goal: mean distance <= {GOAL} mm")
    print(f"\n== free {', '.join(FREE)} (B may move: an exact solution exists)")
    head = f"{'seed':>4} {'start':>6} | {'edit s':>6} {'ev':>3} {'jac':>3} {'whole s':>7} {'ev':>3}"
    head += f" {'jac':>3} {'end mm':>7} | {'pylk s':>6} {'ev':>3} {'jac':>3} {'sims':>4}"
    head += f" | {'peer s':>6} {'ev':>3} {'jac':>3} {'sims':>4} | pylk/edit"
    print(head)
    ratios, ratios_lf, mine, theirs = [], [], [], []
    with one_blas_thread():
        for seed, start in zip(RECOVERY_SEEDS, starts):
            ours = run_edit(start, foot, FREE, args.repeat)
            res = ours["result"]
            peer = best_peer(Peer(start, foot, FREE), args.repeat)
            sims = peer["evaluations"] + peer["jacobians"] * 2 * len(FREE)
            if pylk is not None:
                pl = min((pylk.run(start) for _ in range(args.repeat)),
                         key=lambda r: r["time"] if np.isfinite(r["time"]) else r["total"])
            else:
                pl = {"time": np.nan, "evaluations": 0, "jacobians": 0}
            pl_sims = pl["evaluations"] + 13 * pl["jacobians"]
            ratio = pl["time"] / ours["time"]
            ratios.append(ratio)
            ratios_lf.append(peer["time"] / ours["time"])
            mine.append(ours["time"])
            theirs.append(pl["time"])
            print(
                f"{seed:>4} {mean_distance(start, foot):>6.2f} | {ours['time']:>6.3f} "
                f"{ours['evaluations']:>3} {ours['jacobians']:>3} {ours['total']:>7.3f} "
                f"{res.evaluations:>3} {res.iterations:>3} {ours['mean']:>7.5f} | "
                f"{pl['time']:>6.3f} {pl['evaluations']:>3} {pl['jacobians']:>3} {pl_sims:>4} | "
                f"{peer['time']:>6.3f} {peer['evaluations']:>3} {peer['jacobians']:>3} "
                f"{sims:>4} | {ratio:>4.2f}x {'met' if ours['met'] else 'NOT MET'}"
            )
        print(f"  median time to 0.01 mm: edit {statistics.median(mine):.4f} s, pylinkage peer "
              f"{statistics.median(theirs):.4f} s; median ratio pylk/edit "
              f"{statistics.median(ratios):.2f}x, peer/edit {statistics.median(ratios_lf):.2f}x")
        for line in (
            "  edit s, ev, jac: time, simulates and simulates with derivatives until a design",
            "  within 0.01 mm; whole s, ev, jac: the whole edit and its own counts (it stops one",
            "  step past the first design that meets every goal), end mm: its mean distance.",
            "  pylk, peer s, ev, jac: time, evaluations and forward-difference Jacobians until",
            "  0.01 mm; sims: all their simulates (13 or 14 per Jacobian)",
        ):
            print(line)

        print("\n== default free joints (B on the fixed frame may not move)")
        print(
            f"{'seed':>4} | {'edit mean':>9} {'s':>6} | {'peer mean':>9} {'s':>6} | what stopped it"
        )
        for seed, start in zip(RECOVERY_SEEDS, starts):
            ours = run_edit(start, foot, "", 1)
            peer = Peer(start, foot, "ACDEFG").run()
            why = ours["message"].split("what stopped it: ")[-1]
            print(
                f"{seed:>4} | {ours['mean']:>9.4f} {ours['total']:>6.2f} | {peer['mean']:>9.4f} "
                f"{peer['total']:>6.2f} | {why}"
            )


if __name__ == "__main__":
    main()
