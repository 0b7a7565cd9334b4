"""Benchmark: the interference check (direct manifold3d, broad phase and exact bounds)
against naive trimesh boolean calls on the same parts, measured in the same run.

The Jansen leg, every part, pin and shaft, through the real pipeline (simulate → layers →
parts). Three ways to test its pairs over the cycle:

  check   `linkfab.interference.check_interference` at all 360 poses: volume, clearance
          and sample for every pair, every pose covered by an exact test or bound;
  naive   for every pair at every pose: copy both trimesh meshes, move them, and call
          `trimesh.boolean.intersection([a, b], engine="manifold").volume` (volume only,
          no clearance: trimesh has no mesh distance without python-fcl);
  direct  the same pair-poses as naive, but on manifold3d objects built once:
          `(A.transform(Ta) ^ B.transform(Tb)).volume()`.

naive is timed on a subset of poses (--naive-poses, default 12) and extrapolated to 360;
direct runs the same subset, and both must find the same colliding pair-poses.

Run:  python tests/bench/bench_interference.py [--naive-poses N]
Prints pairs × poses per second and the ratios; asserts only that the results agree.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from linkfab.layering.assign import pinned_layering

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from linkfab.checks import interference as itf
from linkfab.fabrication.parts import make_parts
from linkfab.kinematics.motion import simulate
from linkfab.layering.assign import assign_layers
from linkfab.model.design import load


class Build:
    def __init__(self, path: Path, pinned: bool = False):
        self.linkage = load(path)
        self.motion = simulate(self.linkage)
        self.layering = (pinned_layering(self.linkage, self.motion) if pinned
                         else assign_layers(self.linkage, self.motion))
        self.parts = make_parts(self.linkage, self.layering)


def best_of(fn, reps: int = 3):
    best, out = float("inf"), None
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--naive-poses", type=int, default=12)
    args = ap.parse_args()
    run(Build(ROOT / "designs" / "jansen-leg.toml"), args.naive_poses)
    print()
    # agreement where parts do collide: two bars pinned to one layer
    run(Build(ROOT / "tests" / "fixtures" / "check-crossing-bars.toml", pinned=True),
        args.naive_poses)
    return 0


def run(b: Build, naive_poses: int) -> None:
    import trimesh

    n = b.motion.positions.shape[0]
    itf.check_interference(b)  # warm-up (imports, first tessellation)
    t_check, rep = best_of(lambda: itf.check_interference(b))
    pairs = [(rep.parts.index(p.a), rep.parts.index(p.b)) for p in rep.pairs]
    K = len(pairs)
    print(f"{b.linkage.name}: {len(rep.parts)} parts, {K} pairs tested "
          f"({len(rep.attached)} fastened pair left out), {n} poses")
    print(f"check   {t_check:7.3f} s  {K * n / t_check:>12,.0f} pair-poses/s  "
          f"(meshing {rep.mesh_seconds:.3f} s, {rep.exact_tests} exact manifold3d tests, "
          f"{len(rep.collisions)} colliding pair-poses)")

    # the subset of poses for the brute-force paths
    sub = np.unique(np.linspace(0, n, naive_poses, endpoint=False).astype(int))
    if rep.collisions:  # make sure the subset sees some of them
        sub = np.unique(np.concatenate([sub, [c.sample for c in rep.collisions][::7]]))
    every = list(b.parts) + list(b.parts.fasteners())  # as the check has them
    assert [p.name for p in every] == list(rep.parts)
    meshes = [itf.mesh_part(p) for p in every]
    T = itf.part_transforms(b.linkage, every, b.motion.positions[sub])
    T4 = np.zeros(T.shape[:2] + (4, 4))
    T4[..., :3, :] = T
    T4[..., 3, 3] = 1.0
    tms = [trimesh.Trimesh(m.vertices, m.triangles, process=False) for m in meshes]

    def naive():
        hits = {}
        for k in range(len(sub)):
            for a, c in pairs:
                ma = tms[a].copy()
                ma.apply_transform(T4[k, a])
                mc = tms[c].copy()
                mc.apply_transform(T4[k, c])
                inter = trimesh.boolean.intersection([ma, mc], engine="manifold")
                if not inter.is_empty and inter.volume > itf.VOLUME_TOL:
                    hits[a, c, int(sub[k])] = float(inter.volume)
        return hits

    def direct():
        hits = {}
        for k in range(len(sub)):
            moved = [m.manifold.transform(T[k, i]) for i, m in enumerate(meshes)]
            for a, c in pairs:
                v = (moved[a] ^ moved[c]).volume()
                if v > itf.VOLUME_TOL:
                    hits[a, c, int(sub[k])] = v
        return hits

    t_naive, hits_naive = best_of(naive, reps=1)
    t_direct, hits_direct = best_of(direct, reps=2)
    pp = K * len(sub)
    naive_full = t_naive / len(sub) * n
    print(f"naive   {t_naive:7.3f} s on {len(sub)} poses  {pp / t_naive:>12,.0f} pair-poses/s  "
          f"(extrapolated to {n} poses: {naive_full:.1f} s)")
    print(f"direct  {t_direct:7.3f} s on {len(sub)} poses  {pp / t_direct:>12,.0f} pair-poses/s")
    print(f"ratio   naive trimesh / direct manifold3d, per pair-pose:      "
          f"{t_naive / t_direct:6.1f}x")
    print(f"ratio   naive trimesh ({n} poses, extrapolated) / check:     "
          f"{naive_full / t_check:6.1f}x")
    assert hits_naive.keys() == hits_direct.keys(), hits_naive.keys() ^ hits_direct.keys()
    assert all(abs(hits_naive[k] - hits_direct[k]) < 1e-6 * (1 + hits_direct[k])
               for k in hits_direct)
    got = {(rep.parts.index(c.a), rep.parts.index(c.b), c.sample): c.volume
           for c in rep.collisions if c.sample in set(sub.tolist()) and c.kind == "overlap"}
    assert got.keys() == hits_direct.keys(), got.keys() ^ hits_direct.keys()
    assert all(abs(got[k] - hits_direct[k]) < 1e-9 * (1 + got[k]) for k in got)
    print(f"agree   naive, direct and check find the same {len(hits_direct)} overlapping "
          f"pair-poses (same volumes) on these {len(sub)} poses")


if __name__ == "__main__":
    sys.exit(main())
