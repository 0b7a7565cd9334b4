"""Benchmark: synthesis and sweeps (issue #15, items 3 and 4), in one run.

1. The 11-point four-bar (Pyslvs's target, designs/specs/fourbar-11pt.toml): linkfab
   synthesize (screening, evolution, minimax and the editor, in this process) against
   scipy's differential_evolution over linkfab's own evaluator (the same 10 coordinates
   and bounds, its population evaluated by one batched simulate per generation) and
   pylinkage 1.3's particle_swarm_optimization and differential_evolution_optimization
   over pylinkage's own simulation (a four-bar of Ground, Crank, RRRDyad and a FixedDyad
   coupler point built and run by `step_fast` for each candidate: its 9 parameters are
   the pivots, the crank, coupler and rocker lengths and the coupler point's distance
   and angle, with the same pivot squares and 300 mm bounds). Accuracy = the largest
   distance of any of the 11 points from the coupler path (360 samples). The peers run
   up to PEER_DESIGNS designs or PEER_SECONDS; reported for each: the best within
   linkfab's time, within linkfab's count of designs, and overall, and the time to
   3 mm. linkfab's simulate calls are counted without and with derivatives (a batched
   call is one call), with the designs in them.
2. The ±5 % Jansen recovery (tests/bench/bench_edit_recovery.py's starts and goal: the
   foot G back on the holy-numbers path, mean distance 0.01 mm): `linkfab edit` (B free)
   against scipy least_squares with forward differences over pylinkage's simulation
   (the leg's 11 lengths and B, the parameters pylinkage has; one Jacobian = 13 more
   simulations). Time, simulations without and with derivatives, to 0.01 mm.
3. Screening throughput: 10^5 Jansen variants x 360 samples, 1 and 2 workers.
4. The engine's overhead: a small sweep (8 chunks of 256 variants) in process vs on the
   embedded 2-worker LocalCluster, with and without the cluster's start.

Run:  python tests/bench/bench_synthesis.py
Timings are wall clock on a shared 2-core machine: run it when the machine is quiet.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import linkfab
import linkfab.editing.problem as EP
import linkfab.synthesis.minimax as MM
import linkfab.synthesis.screen as SC
from linkfab.synthesis.engine import Engine
from linkfab.synthesis.objectives import point_distance
from linkfab.synthesis.spec import bind, read_sweep, sweep_from_dict
from linkfab.synthesis.sweep import screen_all
from linkfab.synthesis.synthesize import synthesize

GOAL = 3.0  # mm
PEER_SECONDS = 60.0  # wall time a peer optimiser may run at most
PEER_DESIGNS = 150_000  # and designs


class Counter:
    """Counts linkfab simulate calls (and the designs in them) made by the screening
    and the editor, without and with derivatives."""

    def __init__(self):
        self.calls = self.jac_calls = self.designs = 0
        self.orig = (SC.simulate, EP.simulate, MM.simulate)

    def __enter__(self):
        def counted(lk, **kw):
            m = self.orig[0](lk, **kw)
            b = int(np.prod(m.positions.shape[:-3])) if m.positions.ndim > 3 else 1
            self.designs += b
            if kw.get("derivatives"):
                self.jac_calls += 1
            else:
                self.calls += 1
            return m

        SC.simulate = EP.simulate = MM.simulate = counted
        return self

    def __exit__(self, *exc):
        SC.simulate, EP.simulate, MM.simulate = self.orig


def fourbar() -> None:
    start = linkfab.load(ROOT / "designs" / "fourbar-11pt-start.toml")
    spec = read_sweep(ROOT / "designs" / "specs" / "fourbar-11pt.toml", synthesis=True)
    pts = np.array(spec.edit.targets[0].points)
    print("== 11-point four-bar: largest distance of the 11 points from the coupler path")
    with Counter() as c:
        t0 = time.perf_counter()
        res = synthesize(start, spec, progress=False)
        took = time.perf_counter() - t0
    cap, t_linkfab = c.designs, took
    times = ", ".join(f"{k} {v:.2f} s" for k, v in res.times.items())
    print(f"linkfab synthesize   {res.best.target_errors[0]:8.3f} mm  in {took:6.2f} s  "
          f"({times}); {c.calls} simulate calls + {c.jac_calls} with derivatives, "
          f"{cap:,} designs")
    # scipy DE over linkfab's evaluator, the same bounds
    from scipy.optimize import differential_evolution

    bound = bind(spec, start)
    k = start.joint_index("P")
    best = {"err": np.inf, "t": None, "calls": 0, "designs": 0, "at_ref": np.inf,
            "at_cap": np.inf}
    t0 = time.perf_counter()

    def f(z: np.ndarray) -> np.ndarray:  # z: (V, S) vectorised population
        X = SC.designs(bound, np.atleast_2d(z.T))
        m = linkfab.simulate(start, initial=X, strict=False)
        ok = m.valid.all(axis=-1) & (np.nan_to_num(m.margin, nan=0).min(axis=-1) >= 0.01)
        ok &= SC.lengths_within(start, X, spec.lengths)
        err = np.full(len(X), 1e4)
        if ok.any():
            err[ok] = point_distance(m.positions[ok][:, :, k], pts, "max")
        best["calls"] += 1
        best["designs"] += len(X)
        t = time.perf_counter() - t0
        if err.min() < best["err"]:
            best["err"] = float(err.min())
            if best["err"] <= GOAL and best["t"] is None:
                best["t"] = t
        if t <= t_linkfab:
            best["at_ref"] = best["err"]
        if best["designs"] <= cap:
            best["at_cap"] = best["err"]
        return err

    pop = 40  # popsize x V = 400 designs per generation, as Pyslvs's population
    differential_evolution(f, list(zip(bound.lo, bound.hi)), popsize=pop, seed=1,
                           vectorized=True, updating="deferred", polish=False, tol=0,
                           maxiter=PEER_DESIGNS // (pop * bound.V) - 1,
                           callback=lambda *a, **kw: time.perf_counter() - t0 > PEER_SECONDS)
    took = time.perf_counter() - t0
    reach = "never" if best["t"] is None else f"{best['t']:.2f} s"
    print(f"scipy DE (linkfab)   {best['err']:8.3f} mm  in {took:6.2f} s  (3 mm: {reach}; "
          f"{best['at_ref']:.3f} mm within linkfab's {t_linkfab:.1f} s, {best['at_cap']:.3f} mm "
          f"within its {cap:,} designs); {best['calls']} simulate calls, "
          f"{best['designs']:,} designs")
    peers(pts, cap, t_linkfab)


class PeerFourbar:
    """The 11-point four-bar in pylinkage: one candidate = one pylinkage Linkage built
    and simulated (step_fast, 360 steps); its score is the largest distance of the
    points from the coupler path (1e4 when it does not assemble or locks)."""

    def __init__(self, pts: np.ndarray, cap: int, t_ref: float):
        from pylinkage import Linkage
        from pylinkage.actuators import Crank
        from pylinkage.components import Ground
        from pylinkage.dyads import FixedDyad, RRRDyad

        self.cls = (Linkage, Crank, Ground, FixedDyad, RRRDyad)
        self.pts, self.cap, self.t_ref = pts, cap, t_ref
        self.lo = [-80.0, -80.0, 60.0, -80.0, 5.0, 5.0, 5.0, 5.0, -np.pi]
        self.hi = [-60.0, -60.0, 80.0, -60.0, 300.0, 300.0, 300.0, 300.0, np.pi]

    def reset(self) -> None:
        self.n = 0
        self.best = self.at_ref = self.at_cap = 1e4
        self.reached = None
        self.t0 = time.perf_counter()

    def score(self, d) -> float:
        import math

        Linkage, Crank, Ground, FixedDyad, RRRDyad = self.cls
        t = time.perf_counter() - self.t0
        if self.n >= PEER_DESIGNS or t > PEER_SECONDS:
            return 1e4  # over the cap: no more simulations
        self.n += 1
        ox, oy, bx, by, r, lac, lbc, dap, ang = d
        n = 360
        w = 2 * math.pi / n
        ax, ay = ox + r * math.cos(-w), oy + r * math.sin(-w)
        dx, dy = bx - ax, by - ay
        L = math.hypot(dx, dy)
        err = 1e4
        if abs(lac - lbc) < L < lac + lbc:
            a = (lac * lac - lbc * lbc + L * L) / (2 * L)
            h = math.sqrt(max(lac * lac - a * a, 0.0))
            O, B = Ground(ox, oy, name="O"), Ground(bx, by, name="B")
            A = Crank(anchor=O, radius=r, angular_velocity=w, initial_angle=-w, name="A")
            C = RRRDyad(A.output, B, lac, lbc, ax + a * dx / L - h * dy / L,
                        ay + a * dy / L + h * dx / L, name="C")
            P = FixedDyad(A.output, C, dap, ang, name="P")
            lk = Linkage([O, B, A, C, P], name="fourbar")
            lk.compile()
            path = lk.step_fast(iterations=n, dt=1.0)[:, 4]
            if np.isfinite(path).all():
                err = float(point_distance(path[None], self.pts, "max")[0])
        if err < self.best:
            self.best = err
            if t <= self.t_ref:
                self.at_ref = err
            if self.n <= self.cap:
                self.at_cap = err
            if err <= GOAL and self.reached is None:
                self.reached = t
        return err

    def line(self, name: str) -> str:
        took = time.perf_counter() - self.t0
        reach = "never" if self.reached is None else f"{self.reached:.2f} s"
        return (f"{name:<20} {self.best:8.3f} mm  in {took:6.2f} s  (3 mm: {reach}; "
                f"{self.at_ref:.3f} mm within linkfab's {self.t_ref:.1f} s, "
                f"{self.at_cap:.3f} mm within its {self.cap:,} designs); "
                f"{self.n:,} simulations")


def peers(pts: np.ndarray, cap: int, t_ref: float) -> None:
    try:
        import pylinkage.optimization as po
    except ImportError:
        print("pylinkage: not installed (pip install -e '.[bench]'), not measured")
        return
    class Dims:  # the optimisers read the linkage's constraints and coordinates only
        def get_constraints(self):
            return [0.0] * 9

        def get_coords(self):
            return []

    peer = PeerFourbar(pts, cap, t_ref)
    peer.reset()
    peer.score([-70, -70, 70, -70, 40, 150, 120, 180, 1.2])  # numba's JIT, not timed
    peer.reset()
    po.particle_swarm_optimization(lambda lk, d, pos: peer.score(d), Dims(), dimensions=9,
                                   n_particles=100, iterations=PEER_DESIGNS // 100,
                                   bounds=(peer.lo, peer.hi), order_relation=min,
                                   verbose=False)
    print(peer.line("pylinkage PSO"))

    peer.reset()
    po.differential_evolution_optimization(
        lambda lk, d, pos: peer.score(d), Dims(), bounds=(peer.lo, peer.hi),
        order_relation=min, popsize=40, maxiter=PEER_DESIGNS // 360, tol=0, seed=1,
        polish=False, verbose=False)
    print(peer.line("pylinkage DE"))


LINKS = ("OA", "AC", "BC", "AD", "BD", "CE", "BE", "EF", "DF", "DG", "FG")


class PeerJansen:
    """The Jansen leg in pylinkage from its 11 lengths and B (13 parameters), run by
    step_fast for one turn in 360 steps; residual: G's path less the target's."""

    def __init__(self, foot: np.ndarray):
        sys.path.insert(0, str(ROOT / "tests" / "bench"))
        import peer_pylinkage as pp

        self.pp, self.foot = pp, foot

    def params(self, lk: linkfab.Linkage) -> np.ndarray:
        x = {n: lk.initial[lk.joint_index(n)] for n in lk.joint_names}
        return np.r_[x["B"], [np.linalg.norm(x[a] - x[b]) for a, b in LINKS]]

    def path(self, z: np.ndarray, n: int = 360) -> np.ndarray:
        import math

        from pylinkage import Linkage
        from pylinkage.actuators import Crank
        from pylinkage.components import Ground
        from pylinkage.dyads import RRRDyad

        L = dict(zip(LINKS, z[2:]))
        Bp = (float(z[0]), float(z[1]))
        w = 2 * math.pi / n
        A0 = (L["OA"] * math.cos(-w), L["OA"] * math.sin(-w))
        ci = self.pp._circle_intersections
        try:
            C0 = ci(A0, L["AC"], Bp, L["BC"])[1]
            D0 = ci(A0, L["AD"], Bp, L["BD"])[0]
            E0 = ci(C0, L["CE"], Bp, L["BE"])[1]
            F0 = ci(E0, L["EF"], D0, L["DF"])[1]
            G0 = ci(D0, L["DG"], F0, L["FG"])[0]
        except ValueError:
            return np.full((n, 2), np.nan)
        O, B = Ground(0.0, 0.0, name="O"), Ground(*Bp, name="B")
        A = Crank(anchor=O, radius=L["OA"], angular_velocity=w, initial_angle=-w, name="A")
        C = RRRDyad(A.output, B, L["AC"], L["BC"], *C0, name="C")
        D = RRRDyad(A.output, B, L["AD"], L["BD"], *D0, name="D")
        E = RRRDyad(C, B, L["CE"], L["BE"], *E0, name="E")
        F = RRRDyad(E, D, L["EF"], L["DF"], *F0, name="F")
        G = RRRDyad(D, F, L["DG"], L["FG"], *G0, name="G")
        lk = Linkage([O, A, B, C, D, E, F, G], name="Jansen")
        lk.compile()
        return lk.step_fast(iterations=n, dt=1.0)[:, 7]

    def run(self, start: linkfab.Linkage, goal: float = 0.01) -> dict:
        from scipy.optimize import least_squares

        self.evaluations = self.jacobians = 0
        self.reached, self.best = None, np.inf
        last: dict = {}

        def residual(z: np.ndarray) -> np.ndarray:
            e = self.path(z) - self.foot
            return np.where(np.isfinite(e), e, 1e3).reshape(-1)

        def fun(z: np.ndarray) -> np.ndarray:
            r = residual(z)
            last["z"], last["r"] = z.copy(), r
            self.evaluations += 1
            mean = float(np.mean(np.linalg.norm(r.reshape(-1, 2), axis=-1)))
            self.best = min(self.best, mean)
            if self.reached is None and mean <= goal:
                self.reached = (time.perf_counter() - t0, self.evaluations, self.jacobians)
            return r

        def jac(z: np.ndarray) -> np.ndarray:
            self.jacobians += 1
            r0 = last["r"] if np.array_equal(z, last.get("z")) else residual(z)
            h = np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(z))
            cols = []
            for v in range(len(z)):
                dz = np.zeros_like(z)
                dz[v] = h[v]
                cols.append((residual(z + dz) - r0) / h[v])
            return np.stack(cols, axis=-1)

        self.path(self.params(start))  # numba's JIT, not timed
        t0 = time.perf_counter()
        least_squares(fun, self.params(start), jac=jac, method="trf", max_nfev=500)
        total = time.perf_counter() - t0
        t, ev, jv = self.reached or (np.nan, self.evaluations, self.jacobians)
        return {"time": t, "total": total, "evaluations": ev, "jacobians": jv,
                "mean": self.best}


def recovery() -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(ROOT / "tests" / "bench"))
    from bench_edit_recovery import FREE, run_edit
    from test_edit import RECOVERY_SEEDS, jansen_perturbed

    from linkfab.editing.editor import edit, one_blas_thread

    leg = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    foot = linkfab.simulate(leg).joint("G")
    starts = [jansen_perturbed(leg, s) for s in RECOVERY_SEEDS]
    edit(starts[0], {"target": [{"joint": "G", "points": [[0.0, 0.0]]}]})  # imports
    try:
        peer = PeerJansen(foot)
    except ImportError:
        print("pylinkage: not installed, the recovery peer is not measured")
        return
    print("\n== ±5 % Jansen recovery to a mean distance of 0.01 mm: linkfab edit vs "
          "least_squares (forward differences) over pylinkage")
    print(f"{'seed':>4} | {'edit s':>7} {'sims':>5} {'jac':>4} | {'peer s':>7} {'sims':>5} "
          f"{'jac':>4} {'all':>5} | peer/edit")
    ratios = []
    with one_blas_thread():
        for seed, start in zip(RECOVERY_SEEDS, starts):
            ours = run_edit(start, foot, FREE, 3)
            theirs = min((peer.run(start) for _ in range(3)),
                         key=lambda r: r["time"] if np.isfinite(r["time"]) else r["total"])
            sims = theirs["evaluations"] + 13 * theirs["jacobians"]
            ratio = theirs["time"] / ours["time"]
            ratios.append(ratio)
            print(f"{seed:>4} | {ours['time']:>7.3f} {ours['evaluations']:>5} "
                  f"{ours['jacobians']:>4} | {theirs['time']:>7.3f} {theirs['evaluations']:>5} "
                  f"{theirs['jacobians']:>4} {sims:>5} | {ratio:.2f}x")
    print(f"  median peer/edit: {np.median(ratios):.2f}x (edit: sims without derivatives, "
          "jac: with; peer: evaluations, Jacobians, all = evaluations + 13 per Jacobian)")


def throughput() -> None:
    leg = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    spec = read_sweep(ROOT / "designs" / "specs" / "jansen-sweep.toml")
    spec = sweep_from_dict({"sweep": {"count": 100_000, "seed": 1, "chunk": 4096,
                                      "margin": 0.02},
                            "vary": [{"joint": j, "dx": [-4, 4], "dy": [-4, 4]}
                                     for j in "CDF"],
                            "objective": [{"kind": o.kind, "joint": o.joint,
                                           "weight": o.weight} for o in spec.objectives
                                          if o.goal != "target"]})
    bound = bind(spec, leg)
    print("\n== screening 100 000 Jansen variants x 360 samples (stride, flatness)")
    for jobs in (1, 2):
        t0 = time.perf_counter()
        with Engine(jobs, label="sweep", progress=False) as eng:
            t1 = time.perf_counter()
            sc = screen_all(bound, eng)
        t2 = time.perf_counter()
        print(f"{jobs} worker(s): {sc.evaluated / sc.seconds:8,.0f} variants/s, screening "
              f"{sc.seconds:.1f} s (with the cluster's start and close {t2 - t0:.1f} s; "
              f"start {t1 - t0:.1f} s); {sc.feasible:,} feasible, {sc.kept:,} kept")


def overhead() -> None:
    leg = linkfab.load(ROOT / "designs" / "jansen-leg.toml")
    spec = sweep_from_dict({"sweep": {"count": 2048, "seed": 1, "chunk": 256},
                            "vary": [{"joint": "C", "dx": [-3, 3], "dy": [-3, 3]}],
                            "objective": [{"kind": "stride", "joint": "G"}]})
    bound = bind(spec, leg)
    job = SC.Job.of(bound)
    print("\n== the engine's overhead: 8 chunks of 256 Jansen variants")
    t0 = time.perf_counter()
    for a in range(0, 2048, 256):
        SC.screen_task(job, a, a + 256)
    loop = time.perf_counter() - t0
    t0 = time.perf_counter()
    with Engine(2, progress=False) as eng:
        t1 = time.perf_counter()
        screen_all(bound, eng)
        t2 = time.perf_counter()
    t3 = time.perf_counter()
    print(f"plain loop {loop:.3f} s; Dask 2 workers: run {t2 - t1:.3f} s "
          f"(+{(t2 - t1) - loop / 2:+.3f} s against half the loop), start {t1 - t0:.2f} s, "
          f"close {t3 - t2:.2f} s")


if __name__ == "__main__":
    what = sys.argv[1:] or ["fourbar", "recovery", "throughput", "overhead"]
    for name in what:
        globals()[name]()
