"""The layers stage's swept-clearance check (`sweep`): which pairs of parts meet
anywhere in the continuous motion cycle, and the clearance bounds of the rest.

Parts and their footprints (see `geometry`): every component (bar, plate, and each fixed
component of the frame) is a rounded convex hull of its joints grown by bar_width/2. A
pin (a joint shared by two or more components) joining parts on layers a < b passes
through every layer a..b (with a spacer ring of bar_width on the layers none of its parts
is on), and its bought hardware reaches `below` layers under a and `above` layers over b
(the nut and the bolt head, see `hardware`; none for a motor shaft). Its footprint is the
disc that holds all of that (`pin_keepout`).

Rules of a valid stack:
- two components that share a joint are on different layers;
- two components whose footprints meet anywhere in the cycle are on different layers;
- a component whose footprint meets the disc of pin p anywhere in the cycle (and does not
  contain p) lies below or above every component joined by p, by more than the layers
  p's hardware reaches on that side;
- two pins whose discs meet anywhere in the cycle: their reaches (the span with the
  hardware's layers) share no layer.

A pin goes through the holes of the components it joins, so it is never tested against
them; its disc lies inside each of their footprints (bar_width > hole diameter), so a
part kept off those components on their layers is kept off the pin there too.

Continuous motion. The cycle is checked between samples, not only at them (including the
step from the last sample back to the first when the profile is a closed cycle). For a
step from pose i to pose i+1 let ρ_c be the largest distance a point of part c moves:
exactly the maximum over its hull vertices, since the displacement of a rigid body is
affine in the point (see `geometry.max_displacement`); growth by a disc is rotation
invariant, so ρ_c bounds the footprint too. If, during the step, every point stays
within ρ_c of both its sampled positions (true for a rotation of less than 180° and for
any straight move; checked at the middle of every step, and the step is refined where
the check fails), then at any moment of the step the clearance of two parts is at least
max(d_i, d_{i+1}) − ρ_a − ρ_b, where d is the sampled clearance. A pair counts as apart
only when this bound is > 0 on every step; where it is not, the step is bisected (new
poses simulated) up to `MAX_DEPTH` times, a pose found overlapping makes the pair a
conflict, and a step still not proven apart makes it a conflict too. So "no collision"
holds for the continuous motion, not only at the samples.

Pairs whose boxes over the whole cycle, grown by the parts' largest ρ, stay apart pass
every one of those per-step tests, so they are left out first (steps where a part fails
the midpoint check are bisected for that part alone): in a long linkage most pairs never
come near each other. The rest costs (pairs left × samples) pair-samples; more than
`MAX_PAIR_SAMPLES` are refused before the work, naming the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from linkfab.errors import DesignError, LockupError
from linkfab.kinematics.motion import closing_step, simulate
from linkfab.layering.result import Clearance
from linkfab.layering.solve import (
    TOOL_REACH,
)
from linkfab.model import geometry as geo
from linkfab.model.design import Linkage
from linkfab.model.hardware import keepout_layers, keepout_radius

MAX_DEPTH = 10  # bisections of a sampling step (1/1024 of it) before giving up on a pair
MAX_PAIR_SAMPLES = 10_000_000
"""The most pair-samples the sweep checks (pairs of parts that come near each other over
the cycle × samples): about 2.6 µs and, at most, 100 bytes each; beyond it the layering
is refused before the work (README "Limits")."""
BLOCK = 1 << 20  # entries (sample × pair) each vectorised step of the sweep handles at once
EXACT_BLOCK = 1 << 16  # edge pairs per exact-distance batch (a few kB of temporaries each)


# -- parts and the swept-clearance check ---------------------------------------------------


@dataclass(frozen=True, eq=False)
class Sweep:
    """Result of the continuous-motion check of every relevant pair of parts.

    Parts are the C components (file order) followed by the pins (`linkage.pins` order),
    a pin's footprint the disc of its hardware (bare pin for a motor shaft).
    Pairs q: component–component pairs that do not share a joint, (pin, component)
    pairs where the component does not contain the pin, and pin–pin pairs.

    Attributes:
        names: part names, shape (P,) (components, then pin joints).
        ncomp: C.
        hulls: padded hull joint indices per part, shape (P, Hmax); sizes (P,) the true H.
        radius: footprint growth per part, shape (P,).
        qa, qb: the pairs (part indices), shape (Q,); for pin pairs qa is a pin.
        conflict: per pair, None (proven apart) or (kind, sample, angle, clearance).
        bound: per pair, a lower bound of the clearance over the steps that needed
            exact distances (inf if none did; -inf for conflicts), shape (Q,).
        joint_pairs: component pairs sharing a joint: (i, j, joint name).
        closed: whether the last-to-first step was checked; refined: extra poses.
        rho: per step of the motion's sampling (step k: sample k to k+1, cyclic when
            closed) and part, the largest displacement of the part, shape (K, P).
        step_ok: whether the midpoint check holds for that step and part, shape (K, P).
        cycle_gap: per pair, a lower bound of its clearance at every sample (the gap of
            the two parts' boxes over the whole cycle), shape (Q,).
        grow: per part, the largest ρ over the steps, shape (P,) (cycle_gap − grow_a −
            grow_b bounds the continuous clearance when the midpoint check holds).
    """

    names: tuple[str, ...]
    ncomp: int
    hulls: np.ndarray
    sizes: np.ndarray
    radius: np.ndarray
    qa: np.ndarray
    qb: np.ndarray
    conflict: tuple
    bound: np.ndarray
    joint_pairs: tuple[tuple[int, int, str], ...]
    closed: bool
    refined: int
    rho: np.ndarray
    step_ok: np.ndarray
    cycle_gap: np.ndarray | None = None
    grow: np.ndarray | None = None


def pin_keepout(lk: Linkage) -> dict[str, tuple[float, tuple[int, int]]]:
    """pin -> (radius of its disc, (below, above): layers beyond its span it reaches).
    The disc holds the spacer rings it gets on empty layers of its span (bar_width/2)
    and the pin's own fastener (nut, clip or flange below, head above); a motor shaft has
    no hardware."""
    shafts = {m.joint for m in lk.motors}
    ring = geo.footprint_radius(lk)
    fab = lk.fabrication
    shaft = 0.5 * (lk.drive.shaft.diameter + fab.clearance)
    out = {}
    for p in lk.pins:
        if p in shafts:
            out[p] = (max(ring, geo.pin_radius(lk), shaft), (0, 0))
        else:
            f = lk.fastener(p)
            out[p] = (max(ring, keepout_radius(fab, f)), keepout_layers(fab, f))
    return out


@dataclass(frozen=True)
class _Column:
    """A pin, or a tool, as the layering sees it: a disc at `joint` through the layers
    of `members`, reaching `keep` layers (below, above) past them; a tool's path
    (`tool`) runs down to the bottom of the stack."""

    name: str
    joint: str
    members: tuple[str, ...]
    radius: float
    keep: tuple[int, int]
    tool: bool = False


def columns(lk: Linkage) -> list[_Column]:
    """The pins (joint order), then the tools (`tool:<name>`, file order)."""
    keep = pin_keepout(lk)
    out = [_Column(p, p, lk.components_of(p), keep[p][0], keep[p][1]) for p in lk.pins]
    for t in lk.tools:
        r = 0.5 * (t.diameter + lk.fabrication.clearance)
        out.append(_Column(f"tool:{t.name}", t.joint, lk.components_of(t.joint), r,
                           (TOOL_REACH, 0), True))
    return out


def _parts(lk: Linkage):
    cols = columns(lk)
    hulls = [geo.hull_joints(lk, c) for c in lk.components]
    hulls += [np.array([lk.joint_index(c.joint)]) for c in cols]
    sizes = np.array([len(h) for h in hulls])
    hmax = int(sizes.max())
    pad = np.array([np.concatenate([h, np.repeat(h[-1:], hmax - len(h))]) for h in hulls])
    C = len(lk.components)
    radius = np.array([geo.footprint_radius(lk)] * C + [c.radius for c in cols])
    names = tuple(lk.components) + tuple(c.name for c in cols)
    return names, C, pad, sizes, radius


def _pairs(lk: Linkage, C: int):
    comps = list(lk.components.values())
    qa, qb, joint_pairs = [], [], []
    for i in range(C):
        for j in range(i + 1, C):
            shared = [x for x in comps[i].joints if x in comps[j].joints]
            if shared:
                joint_pairs.append((i, j, shared[0]))
            else:
                qa.append(i)
                qb.append(j)
    cols = columns(lk)
    for n, col in enumerate(cols):
        for d in range(C):
            if col.joint not in comps[d].joints:
                qa.append(C + n)
                qb.append(d)
    for n in range(len(cols)):  # pin pairs: their hardware (or bare pins, tools) may meet
        for m in range(n + 1, len(cols)):
            qa.append(C + n)
            qb.append(C + m)
    return np.array(qa, int), np.array(qb, int), tuple(joint_pairs)


def _distance(pos, s, a, b, hulls, sizes, radius) -> np.ndarray:
    """Signed clearance of pairs (a[m], b[m]) in poses pos[s[m]], shape (M,), computed
    per group of equal hull sizes (no padding cost)."""
    out = np.empty(len(s))
    if not len(s):
        return out
    key = sizes[a] * (int(sizes.max()) + 1) + sizes[b]
    for kv in np.unique(key):
        mm = np.nonzero(key == kv)[0]
        ha, hb = int(sizes[a[mm[0]]]), int(sizes[b[mm[0]]])
        step = max(1, EXACT_BLOCK // (ha * hb))  # the edge-pair temporaries stay small
        for c in range(0, len(mm), step):
            m = mm[c:c + step]
            A = pos[s[m, None], hulls[a[m], :ha]]
            B = pos[s[m, None], hulls[b[m], :hb]]
            out[m] = geo.footprint_distance(A, 0.0, B, 0.0) - radius[a[m]] - radius[b[m]]
    return out


def sweep(linkage: Linkage, phi: np.ndarray, positions: np.ndarray,
          closing: float | None | str = "auto") -> Sweep:
    """Check every relevant pair of parts over the continuous motion (module docstring).

    Args:
        linkage: the design.
        phi: motor profile of the samples, radians, shape (n,).
        positions: the poses, shape (n, J, 2) (`Motion.positions` of one design).
        closing: the step of φ from the last sample back to the first (`Motion.closing`),
            None for an open profile; "auto": as `simulate` finds it for the design's
            own profile kind.
    Returns:
        The Sweep (conflicts and clearance bounds per pair).
    Raises:
        LockupError: the linkage locks up between two samples.
    """
    if isinstance(closing, str):
        closing = closing_step(linkage, phi, uniform=linkage.motion.angles is None)
    run = _PairSweep(linkage, phi, np.asarray(positions, float), closing)
    if run.K:
        run.prune_cycle()
    run.broad_phase()
    if run.K:
        run.bisect(run.open_steps())
    return run.result()


class _PairSweep:
    """One run of `sweep`: the steps of the motion, the pairs still live, and what is
    known of each (its first conflict, its clearance bound), refined stage by stage."""

    def __init__(self, lk: Linkage, phi: np.ndarray, pos: np.ndarray, closing: float | None):
        self.lk, self.phi, self.pos = lk, phi, pos
        self.names, C, self.hulls, self.sizes, self.radius = _parts(lk)
        self.ncomp = C
        qa, qb, self.joint_pairs = _pairs(lk, C)
        self.qa_all, self.qb_all = qa, qb
        n = self.n = len(phi)
        self.closed = closing is not None
        K = self.K = n if self.closed else max(n - 1, 0)
        self.i0 = np.arange(K)
        self.i1 = (self.i0 + 1) % n
        self.ph0, self.ph1 = phi[self.i0], phi[self.i1].copy()
        if self.closed:
            self.ph1[-1] = phi[-1] + closing
        self.tol = 1e-9 * (1.0 + float(np.abs(pos).max()))
        self.npart = len(self.names)
        self.per = max(1, BLOCK // (self.npart * self.hulls.shape[1]))  # poses per block
        self.refined = K
        self.conflict_all: list = [None] * len(qa)
        self.bound_all = np.full(len(qa), np.inf)
        bb = self.bb = np.empty((n, self.npart, 4))  # the cores' boxes at every sample
        for a in range(0, n, self.per):
            bb[a:a + self.per] = geo.bounding_boxes(pos[a:a + self.per][:, self.hulls])
        self.cyc = np.concatenate([bb[..., :2].min(axis=0), bb[..., 2:].max(axis=0)], axis=-1)
        ra, rb = self.radius[qa], self.radius[qb]
        self.cycle_gap = geo.box_gap(self.cyc[qa], self.cyc[qb]) - ra - rb  # at every sample
        _check_work(lk, n, int(np.count_nonzero(self.cycle_gap <= 0)), at_least=True)
        self.grow = np.zeros(self.npart)
        self.live = np.arange(len(qa))
        if K:
            self.mid, self.Pm, self.rho, self.aok = self.level(
                self.ph0, self.ph1, pos[self.i0], pos[self.i1], self.i0)
        else:
            self.rho = self.aok = None
        self.keep_live()

    def level(self, ph0, ph1, P0, P1, origin):
        """Midpoint poses, per-part step displacement ρ (S, P) and midpoint check."""
        mid = 0.5 * (ph0 + ph1)
        Pm = _simulate_between(self.lk, mid, origin, self.phi)
        S, per, hulls, tol = len(mid), self.per, self.hulls, self.tol
        rho, aok = np.empty((S, self.npart)), np.empty((S, self.npart), bool)
        for a in range(0, S, per):
            w = slice(a, a + per)
            V0, V1, Vm = P0[w][:, hulls], P1[w][:, hulls], Pm[w][:, hulls]
            r = rho[w] = geo.max_displacement(V0, V1)
            aok[w] = (geo.max_displacement(V0, Vm) <= r + tol) & (
                geo.max_displacement(V1, Vm) <= r + tol
            )
        return mid, Pm, rho, aok

    def keep_live(self) -> None:
        """Narrow the pair arrays to the live pairs."""
        live = self.live
        self.qa, self.qb = self.qa_all[live], self.qb_all[live]
        self.ra, self.rb = self.radius[self.qa], self.radius[self.qb]
        self.conflict: list = [None] * len(live)
        self.bound = np.full(len(live), np.inf)

    def prune_cycle(self) -> None:
        """Whole cycle: where the midpoint check holds, every point of a part stays within
        ρ of its sampled positions, so a pair whose boxes over the cycle, grown by the
        largest ρ, stay apart is apart over the continuous motion. The per-step tests
        would prove it step by step (the same bounds), so such pairs are left out. Steps
        where a part fails the midpoint check (a rocker turning back) are bisected for
        that part, as the pairs would be, and the poses added join its box."""
        qa, qb, aok, rho = self.qa_all, self.qb_all, self.aok, self.rho
        grow = np.where(aok, rho, 0.0).max(axis=0)
        plain = aok.all(axis=0)
        grow, steady, ext, extra = _refine_parts(
            self.level, self.ph0, self.ph1, self.pos[self.i0], self.pos[self.i1], self.i0,
            self.mid, self.Pm, aok, grow, self.hulls, self.cyc)
        self.grow = grow
        self.refined += extra
        reach = (geo.box_gap(ext[qa], ext[qb]) - self.radius[qa] - self.radius[qb]
                 - grow[qa] - grow[qb])
        apart = steady[qa] & steady[qb] & (reach > 0)
        self.live = np.nonzero(~apart)[0]
        _check_work(self.lk, self.n, len(self.live))
        # pairs left out are proven apart; their bound over the continuous motion is
        # `reach`, or none is needed (inf) when no step of theirs was bisected, as before
        out = np.nonzero(apart & ~(plain[qa] & plain[qb]))[0]
        self.bound_all[out] = reach[out]
        self.keep_live()

    def record(self, q, kind, sample, angle, clr) -> None:
        """A conflict of live pairs q: the earliest sample is kept, overlaps first."""
        for qq, ss, aa, cc in zip(q.tolist(), sample.tolist(), angle.tolist(), clr.tolist()):
            old = self.conflict[qq]
            if old is None or (ss, kind != "overlap") < (old[1], old[0] != "overlap"):
                self.conflict[qq] = (kind, int(ss), float(aa), float(cc))
            self.bound[qq] = -np.inf

    def broad_phase(self) -> None:
        """Boxes of the cores at every sample, in blocks of samples, then exact clearances
        where the boxes do not decide; overlaps at samples are recorded. Leaves `D` (the
        clearance bounds, exact where computed) and `unsafe` (steps not proven by them)."""
        n, K, qa, qb, ra, rb = self.n, self.K, self.qa, self.qb, self.ra, self.rb
        Q = len(qa)
        rows = self.rows = max(1, BLOCK // max(Q, 1))
        D = np.empty((n, Q))  # lower bounds of the clearance, then exact where needed
        for a in range(0, n, rows):
            b = self.bb[a:a + rows]
            D[a:a + rows] = geo.box_gap(b[:, qa], b[:, qb]) - ra - rb
        E = D <= 0
        if K:
            unsafe = np.empty((K, Q), bool)
            for a in range(0, K, rows):
                w = slice(a, a + rows)
                need = self.rho[w][:, qa] + self.rho[w][:, qb]
                ok = self.aok[w][:, qa] & self.aok[w][:, qb]
                unsafe[w] = ~(ok & (np.maximum(D[self.i0[w]], D[self.i1[w]]) > need))
            E[self.i0] |= unsafe
            E[self.i1] |= unsafe
            self.unsafe = unsafe
        for a in range(0, n, rows):  # exact clearances where the boxes do not decide
            si, qi = np.nonzero(E[a:a + rows])
            si += a
            D[si, qi] = _distance(self.pos, si, qa[qi], qb[qi], self.hulls, self.sizes,
                                  self.radius)
        over = E & (D <= 0)
        del E
        hit = np.nonzero(over.any(axis=0))[0]
        if len(hit):
            first = np.argmax(over[:, hit], axis=0)
            self.record(hit, "overlap", first, self.phi[first], D[first, hit])
        self.D, self.hit = D, hit

    def open_steps(self) -> tuple[np.ndarray, ...]:
        """The steps the boxes leave open, with exact clearances at both ends: most are
        proven here (the first pass of `bisect`), in blocks of steps. Returns the rest as
        (step k, pair q, clearance at its start d0, at its end d1)."""
        dead = self.dead = np.zeros(len(self.qa), bool)
        dead[self.hit] = True
        D, rho, aok, qa, qb, rows = self.D, self.rho, self.aok, self.qa, self.qb, self.rows
        ks, qs, d0s, d1s = [], [], [], []
        for a in range(0, self.K, rows):
            k, q = np.nonzero(self.unsafe[a:a + rows])
            k += a
            keep = ~dead[q]
            k, q = k[keep], q[keep]
            d0, d1 = D[self.i0[k], q], D[self.i1[k], q]
            nd = rho[k, qa[q]] + rho[k, qb[q]]
            best = np.maximum(d0, d1)
            safe = aok[k, qa[q]] & aok[k, qb[q]] & (best > nd)
            np.minimum.at(self.bound, q[safe], best[safe] - nd[safe])
            u = ~safe
            ks.append(k[u])
            qs.append(q[u])
            d0s.append(d0[u])
            d1s.append(d1[u])
        del self.unsafe, self.D
        empty_i, empty_f = np.zeros(0, int), np.zeros(0)
        return (np.concatenate(ks or [empty_i]), np.concatenate(qs or [empty_i]),
                np.concatenate(d0s or [empty_f]), np.concatenate(d1s or [empty_f]))

    def bisect(self, open_steps: tuple[np.ndarray, ...]) -> None:
        """Bisect the open steps, up to MAX_DEPTH times: a step is proven when its pair's
        clearance at either end exceeds both parts' ρ, refused where the pair overlaps at
        a midpoint, and a "sweep" conflict when still open at the finest level."""
        k, q, d0, d1 = open_steps
        qa, qb, dead = self.qa, self.qb, self.dead
        ph0, ph1, mid, Pm, rho, aok = self.ph0, self.ph1, self.mid, self.Pm, self.rho, self.aok
        origin = self.i0
        P0, P1 = self.pos[self.i0], self.pos[self.i1]
        for depth in range(MAX_DEPTH + 1):
            if not len(k):
                break
            nd = rho[k, qa[q]] + rho[k, qb[q]]
            okq = aok[k, qa[q]] & aok[k, qb[q]]
            best = np.maximum(d0, d1)
            safe = okq & (best > nd)
            np.minimum.at(self.bound, q[safe], best[safe] - nd[safe])
            u = ~safe
            k, q, d0, d1, nd, best = k[u], q[u], d0[u], d1[u], nd[u], best[u]
            if not len(k):
                break
            dm = _distance(Pm, k, qa[q], qb[q], self.hulls, self.sizes, self.radius)
            ov = dm <= 0
            if ov.any():
                self.record(q[ov], "overlap", origin[k[ov]], mid[k[ov]], dm[ov])
                dead[q[ov]] = True
                u = ~dead[q]
                k, q, d0, d1, dm, nd, best = k[u], q[u], d0[u], d1[u], dm[u], nd[u], best[u]
            if not len(k):
                break
            if depth == MAX_DEPTH:
                self.record(q, "sweep", origin[k], ph0[k], best - nd)
                break
            # bisect the steps still open: children (ph0, mid) and (mid, ph1)
            uk, inv = np.unique(k, return_inverse=True)
            U = len(uk)
            ph0, ph1 = np.concatenate([ph0[uk], mid[uk]]), np.concatenate([mid[uk], ph1[uk]])
            P0, P1 = np.concatenate([P0[uk], Pm[uk]]), np.concatenate([Pm[uk], P1[uk]])
            origin = np.concatenate([origin[uk], origin[uk]])
            mid, Pm, rho, aok = self.level(ph0, ph1, P0, P1, origin)
            self.refined += 2 * U
            k = np.concatenate([inv, inv + U])
            q = np.concatenate([q, q])
            d0, d1 = np.concatenate([d0, dm]), np.concatenate([dm, d1])

    def result(self) -> Sweep:
        for j, q in enumerate(self.live.tolist()):
            self.conflict_all[q] = self.conflict[j]
        self.bound_all[self.live] = self.bound
        if self.K:
            rho0, aok0 = self.rho, self.aok
        else:
            rho0 = np.zeros((0, self.npart))
            aok0 = rho0.astype(bool)
        return Sweep(self.names, self.ncomp, self.hulls, self.sizes, self.radius, self.qa_all,
                     self.qb_all, tuple(self.conflict_all), self.bound_all, self.joint_pairs,
                     self.closed, self.refined if self.K else 0, rho0, aok0, self.cycle_gap,
                     self.grow)


def _refine_parts(level, ph0, ph1, P0, P1, origin, mid, Pm, aok, grow, hulls, cyc):
    """Bisect, part by part, the steps that fail the midpoint check, up to MAX_DEPTH
    times. Returns (grow, steady, boxes, poses): per part the largest ρ over the steps
    and sub-steps that pass, whether every step passes at some depth, and its box over
    the cycle with the poses added (shape (P, 4)); the number of poses simulated."""
    steps = np.nonzero(~aok.all(axis=1))[0]
    steady = np.ones(aok.shape[1], bool)
    poses = 0
    if not len(steps):
        return grow, steady, cyc, poses
    lo, hi = cyc[:, :2].copy(), cyc[:, 2:].copy()
    a0, a1, Q0, Q1, org = ph0[steps], ph1[steps], P0[steps], P1[steps], origin[steps]
    m, Qm, fail = mid[steps], Pm[steps], ~aok[steps]
    for depth in range(MAX_DEPTH + 1):
        V = Qm[:, hulls]  # the midpoints join the boxes of the parts that fail there
        f = fail[:, :, None]
        lo = np.minimum(lo, np.where(f, V.min(axis=2), np.inf).min(axis=0))
        hi = np.maximum(hi, np.where(f, V.max(axis=2), -np.inf).max(axis=0))
        if depth == MAX_DEPTH:
            break
        a0, a1 = np.concatenate([a0, m]), np.concatenate([m, a1])
        Q0, Q1 = np.concatenate([Q0, Qm]), np.concatenate([Qm, Q1])
        org, parent = np.concatenate([org, org]), np.concatenate([fail, fail])
        m, Qm, r, ok = level(a0, a1, Q0, Q1, org)
        poses += len(m)
        grow = np.maximum(grow, np.where(parent & ok, r, 0.0).max(axis=0))
        fail = parent & ~ok
        keep = fail.any(axis=1)
        if not keep.any():
            break
        a0, a1, Q0, Q1, org, m, Qm, fail = (x[keep] for x in (a0, a1, Q0, Q1, org, m, Qm,
                                                                fail))
    if fail.any():  # still failing at the finest bisection
        steady = ~fail.any(axis=0)
    return grow, steady, np.concatenate([lo, hi], axis=1), poses


def _check_work(lk: Linkage, n: int, pairs: int, at_least: bool = False) -> None:
    """Refuse a sweep of more than MAX_PAIR_SAMPLES pair-samples, before the work."""
    if n * pairs > MAX_PAIR_SAMPLES:
        most = max(1, MAX_PAIR_SAMPLES // max(pairs, 1))
        raise DesignError(
            f"{lk.source}: {n} samples are too many for the layering of this design: it "
            f"checks {'at least ' if at_least else ''}{pairs} pairs of parts that come "
            "near each other at every sample "
            f"({n * pairs / 1e6:.1f} million pair-samples, at most "
            f"{MAX_PAIR_SAMPLES / 1e6:g} million are allowed): use at most {most} samples"
            f"{' (fewer if more pairs come near)' if at_least else ''} ([motion] samples, or "
            "--samples)"
        )


def _simulate_between(lk: Linkage, angles: np.ndarray, origin: np.ndarray, phi) -> np.ndarray:
    try:
        return simulate(lk, angles=angles, strict=True).positions
    except LockupError as e:
        i = int(origin[e.sample])
        j = (i + 1) % len(phi)
        raise LockupError(
            f"{lk.source}: the motion cycle locks up between samples {i} and {j} "
            f"(motor angle {math.degrees(e.angle):.4f}°): joint '{e.joint}' cannot be "
            f"placed, the triangle inequality fails",
            sample=i,
            angle=e.angle,
            joint=e.joint,
        ) from None


def least_clearance(pos, phi, sw: Sweep, qs: np.ndarray) -> tuple[Clearance, float]:
    """The least sampled clearance over pairs `qs` (first sample, then pair, on ties)
    and a lower bound of it over the continuous motion: exact per step where the step
    test holds, else the bound found by refining that step (in sw.bound).

    Pairs are measured in the order of their cycle-box bounds, in blocks, and the rest
    are skipped once their bounds exceed both results found (they cannot lower them): a
    long linkage has many same-layer pairs that never come near each other."""
    n, C, K = len(phi), sw.ncomp, len(sw.rho)
    a_all, b_all = sw.qa[qs], sw.qb[qs]
    if sw.cycle_gap is None:
        lo_s = np.full(len(qs), -np.inf)
        lo_c = lo_s
    else:
        lo_s = sw.cycle_gap[qs]
        lo_c = lo_s - (sw.grow[a_all] + sw.grow[b_all] if K else 0.0)
    order = np.argsort(lo_c, kind="stable")
    tail_s = np.minimum.accumulate(lo_s[order][::-1])[::-1]  # least lo_s from j on
    cbound = float(np.min(sw.bound[qs]))
    best: tuple | None = None  # (value, sample, position in qs)
    step = max(1, BLOCK // max(n, 1))
    i0 = np.arange(K)
    i1 = (i0 + 1) % n
    for j in range(0, len(qs), step):
        if best is not None and lo_c[order[j]] > cbound and tail_s[j] > best[0]:
            break
        cols = np.sort(order[j:j + step])
        a, b = a_all[cols], b_all[cols]
        s = np.repeat(np.arange(n), len(cols))
        d = _distance(pos, s, np.tile(a, n), np.tile(b, n), sw.hulls, sw.sizes, sw.radius)
        m = int(np.argmin(d))
        cand = (float(d[m]), m // len(cols), int(cols[m % len(cols)]))
        if best is None or cand < best:
            best = cand
        d = d.reshape(n, len(cols))
        if K:
            val = np.maximum(d[i0], d[i1]) - sw.rho[:, a] - sw.rho[:, b]
            ok = sw.step_ok[:, a] & sw.step_ok[:, b] & (val > 0)
            cbound = min(cbound, float(np.min(np.where(ok, val, np.inf))))
        cbound = min(cbound, float(d.min()))
    value, smp, pq = best
    q = int(qs[pq])
    clear = Clearance(sw.names[sw.qa[q]], sw.names[sw.qb[q]], int(smp), float(phi[smp]),
                      value, bool(sw.qa[q] >= C))
    return clear, cbound


