"""Motion stage: vectorised evaluation of the plan over samples (and designs), with the
exact state derivatives ∂x/∂x̄ by the recursive chain rule through the same order.

Every rule is evaluated on whole arrays of shape ``batch + (n,)``: the only Python loop
is over the plan's steps (one per joint). The derivative of each rule sits beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from linkfab.errors import DesignError, LockupError
from linkfab.model.design import MAX_COORD, MAX_SAMPLES, Linkage, whole_turns
from linkfab.model.plan import Plan, Step, plan

# h² below -_LOCK_TOL·l̄_ik² means the triangle cannot close (rounding at t = ±1 is not).
_LOCK_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class Motion:
    """The result of one evaluation of a linkage's motion cycle.

    Shapes use ``B`` for the batch dimensions of `initial` (empty for a single design),
    n samples and J joints.

    Attributes:
        positions: joint positions x, shape B + (n, J, 2); NaN where undefined.
        angles: motor profile φ_i in radians, shape B + (n,).
        joint_names: the J joint names, in the order of the position arrays.
        valid: whether every triangle closes at each sample, shape B + (n,).
        margin: smallest 1 − |t| over the non-rigid triangle rules, shape B + (n,)
            (1.0 where there is none; NaN where the sample is invalid).
        triangle_margins: 1 − |t| for each non-rigid triangle, shape B + (n, T)
            (computed on first access).
        triangle_joints: the T joints placed by those triangles, in plan order.
        jacobian: ∂x_k/∂x̄_m, shape B + (n, J, 2, J, 2) (numerator layout), or None.
        t2: t² of each non-rigid triangle, shape B + (T, n): the storage that
            `triangle_margins` is computed from on first access.
        closing: the step of φ from the last sample back to the first (radians) when the
            profile is a closed cycle, else None: 2π/n for a uniform profile (2π for one
            sample: a whole turn), the swing back for an explicit one (`closing_step`).
    """

    positions: np.ndarray
    angles: np.ndarray
    joint_names: tuple[str, ...]
    valid: np.ndarray
    margin: np.ndarray
    triangle_joints: tuple[str, ...]
    jacobian: np.ndarray | None = None
    t2: np.ndarray = field(default=None, repr=False)  # t² of each triangle, B + (T, n)
    closing: float | None = None

    @cached_property
    def triangle_margins(self) -> np.ndarray:
        """1 − |t| of each non-rigid triangle, B + (n, T); NaN at invalid samples."""
        tm = np.subtract(1.0, np.sqrt(self.t2))
        if not self.valid.all():  # margins mean nothing where the linkage cannot be placed
            tm[np.broadcast_to(~self.valid[..., None, :], tm.shape)] = np.nan
        return _last_to(tm, 2)

    def joint(self, name: str) -> np.ndarray:
        """Trajectory of joint `name`, shape B + (n, 2)."""
        try:
            k = self.joint_names.index(name)
        except ValueError:
            raise DesignError(f"unknown joint '{name}'") from None
        return self.positions[..., k, :]

    @property
    def complete(self) -> bool:
        """True when every sample of every design is valid (the cycle completes)."""
        return bool(np.all(self.valid))

    @property
    def samples(self) -> int:
        return self.positions.shape[-3]


def motor_profile(linkage: Linkage, samples: int | None = None, angles=None) -> np.ndarray:
    """The motor profile φ_i in radians, shape (n,): `angles` (radians) if given, else
    `samples` uniform steps 2πi/n, else the design's [motion] table."""
    if angles is not None:
        phi = np.array(angles, dtype=float).reshape(-1)
        if samples is not None and samples != phi.size:
            raise DesignError(
                f"{linkage.source}: samples = {samples} but angles has {phi.size} entries"
            )
        if phi.size == 0 or not np.all(np.isfinite(phi)):
            raise DesignError(f"{linkage.source}: angles must be a non-empty list of finite radians")
        if phi.size > MAX_SAMPLES:
            raise DesignError(f"{linkage.source}: angles has {phi.size} entries: at most "
                              f"{MAX_SAMPLES} are allowed")
        return phi
    if samples is not None:
        try:
            whole = not isinstance(samples, bool) and int(samples) == samples and samples >= 1
        except (OverflowError, ValueError, TypeError):
            whole = False
        if not whole:
            raise DesignError(f"{linkage.source}: samples must be a positive integer, got {samples!r}")
        if samples > MAX_SAMPLES:
            raise DesignError(f"{linkage.source}: samples = {samples}: at most {MAX_SAMPLES} "
                              "are allowed")
        for i, m in enumerate(linkage.motors):
            if not whole_turns(m.speed):
                raise DesignError(
                    f"{linkage.source}: motor #{i + 1} on '{m.joint}': speed {m.speed:g} does "
                    "not make a whole number of turns per uniform cycle")
        return np.arange(int(samples)) * (2.0 * np.pi / int(samples))
    return linkage.motion.phi()


def closing_step(linkage: Linkage, phi: np.ndarray, uniform: bool) -> float | None:
    """The step of φ from the last sample back to the first when the profile is a closed
    cycle, else None. A uniform profile always closes forward by 2π/n (its motors make
    whole turns). An explicit profile closes when it returns to its start within its
    largest step (a swing 0 → 45° → −45° → 0) or, when every motor speed is an integer
    (the pose is 2π-periodic), does so modulo a full turn."""
    n = len(phi)
    if not linkage.motors or n == 0:
        return None
    if uniform:
        return 2.0 * math.pi / n
    if n < 2:
        return None
    big = float(np.abs(np.diff(phi)).max()) * (1 + 1e-9) + 1e-12
    raw = float(phi[0] - phi[-1])
    if 0 < abs(raw) <= big:
        return raw
    if all(whole_turns(m.speed) for m in linkage.motors):
        d = (raw + math.pi) % (2 * math.pi) - math.pi
        if 0 < abs(d) <= big:
            return float(d)
    return None


def simulate(
    linkage: Linkage,
    *,
    samples: int | None = None,
    angles=None,
    initial=None,
    derivatives: bool = False,
    strict: bool = True,
) -> Motion:
    """Evaluate the motion cycle of `linkage` by its reconstruction plan.

    Args:
        linkage: the design.
        samples: n uniform samples φ_i = 2πi/n (default: the design's [motion]).
        angles: an explicit motor profile in radians, shape (n,) (then `samples`, if
            given, must be n).
        initial: x̄ to use instead of `linkage.initial`, shape B + (J, 2) with any
            leading batch dimensions B; every output array gains B.
        derivatives: also compute `Motion.jacobian` (∂x/∂x̄).
        strict: raise LockupError at the first sample where a triangle cannot close;
            otherwise mark it in `valid` and leave NaN where positions are undefined.
    Returns:
        The Motion.
    Raises:
        LockupError: strict and the cycle locks up (names sample, angle, joint).
        DesignError: bad `initial` shape or values, bad samples/angles.
    """
    pl = plan(linkage)
    uniform = angles is None and (samples is not None or linkage.motion.angles is None)
    phi = motor_profile(linkage, samples, angles)
    xbar = linkage.initial if initial is None else np.asarray(initial, dtype=float)
    J = len(linkage.joint_names)
    if xbar.ndim < 2 or xbar.shape[-2:] != (J, 2):
        raise DesignError(
            f"{linkage.source}: initial must have shape (..., {J}, 2), got {xbar.shape}"
        )
    if initial is not None and not np.all(np.abs(xbar) <= MAX_COORD):  # NaN fails too
        where = np.argwhere(~(np.abs(xbar) <= MAX_COORD))[0]
        raise DesignError(
            f"{linkage.source}: initial: joint '{linkage.joint_names[where[-2]]}' has a "
            f"coordinate {xbar[tuple(where)]!r} that is not finite or outside ±{MAX_COORD:g} mm")
    n = phi.shape[0]
    out = _Out(xbar.shape[:-2], n, J, len(pl.triangles), derivatives)
    consts = _step_constants(linkage, pl, xbar, initial is None)
    # per motor step, x_k − x_j = (x̄_k − x̄_j)·e^{iθ} (complex, B + (n,)); the bare e^{iθ}
    # of each motor only for the Jacobian
    rots = [_rotation(m, phi, uniform) for m in linkage.motors] if derivatives else None
    turned = {n: _rotation(linkage.motors[s.motor], phi, uniform, consts[n]["d"])
              if rots is None or len(phi) >= 1024 else rots[s.motor] * consts[n]["d"]
              for n, s in enumerate(pl.steps) if s.rule == "motor"}
    if derivatives:  # Jacobian rows: 2·(column range)·m complex entries per joint
        widest = max(_width(c.cols) for c in _jac_layout(pl).values())
        chunk = max(256, _JAC_BUDGET // (2 * widest))
    else:
        chunk = _CHUNK
    chunk = -(-n // -(-n // chunk))  # blocks of equal size, none larger than chunk
    blocks = [slice(s0, min(n, s0 + chunk)) for s0 in range(0, n, chunk)]

    with np.errstate(invalid="ignore", divide="ignore"):
        for sl in blocks:
            _evaluate(pl, consts, turned, rots, sl, out)
    if pl.redundant:
        _check_redundant(linkage, pl, xbar, out, strict)
    return out.motion(linkage, pl, phi, strict, consts[-1],
                      closing_step(linkage, phi, uniform))


def _check_redundant(lk: Linkage, pl: Plan, xbar: np.ndarray, out: _Out, strict: bool) -> None:
    """Joint pairs of a component that no rule holds together must keep their distance;
    where they do not, the design is over-constrained and cannot move that way."""
    names = lk.joint_names
    tol = 1e-7 * max(1.0, float(np.abs(xbar).max()))
    for comp, a, b in pl.redundant:
        d = np.abs(out.pos[..., a, :] - out.pos[..., b, :])
        d0 = np.hypot(*(xbar[..., a, :] - xbar[..., b, :]).T)
        err = np.abs(d - np.asarray(d0).T[..., None])
        bad = err > tol  # NaN (already invalid) compares False
        if not bad.any():
            continue
        if strict:
            where = np.argwhere(bad)[0]
            i = int(where[-1])
            raise DesignError(
                f"{lk.source}: component '{comp}' is over-constrained: the rules place "
                f"'{names[b]}' without it, and its length {names[a]}–{names[b]} changes by "
                f"{float(err[tuple(where)]):.4g} mm at sample {i}; remove the redundant "
                f"component or correct its joints"
            )
        out.lock(b, slice(0, out.n), bad)


# Samples per block: blocks keep the temporaries in cache (a loop over blocks of
# thousands of samples, not over samples); larger blocks spill from L2, smaller ones pay
# numpy's per-call overhead more often (16384 was fastest on Jansen at n = 100 000).
_CHUNK = 16384
_JAC_BUDGET = 1 << 17  # complex Jacobian entries per row and block (8192 samples on Jansen)


class _Out:
    """Output arrays of one evaluation, filled block by block."""

    def __init__(self, batch: tuple, n: int, J: int, T: int, deriv: bool):
        self.batch, self.n, self.J = batch, n, J
        # Positions as complex x + iy, sample axis last in storage: each joint's path is
        # one contiguous block (n, 2) of floats; the Motion gets a view with the
        # documented axis order.
        self.pos = np.empty(batch + (J, n), dtype=complex)
        self.tm = np.empty(batch + (T, n))
        self.fail: np.ndarray | None = None  # joint index that failed, made at the first lock
        # ∂(x_k + i y_k)/∂x̄_{m,b} as complex B + (J, J, 2, n): zeros where m is not an
        # ancestor of k (those pages are never written)
        self.jac = np.zeros(batch + (J, J, 2, n), dtype=complex) if deriv else None

    def lock(self, k: int, sl: slice, bad: np.ndarray) -> None:
        if self.fail is None:
            self.fail = np.full(self.batch + (self.n,), -1, dtype=np.int64)
        f = self.fail[..., sl]
        f[np.broadcast_to(bad, f.shape) & (f < 0)] = k

    def motion(self, lk: Linkage, pl: Plan, phi: np.ndarray, strict: bool, inv_a2,
               closing: float | None) -> Motion:
        names = lk.joint_names
        valid = np.ones(self.batch + (self.n,), bool) if self.fail is None else self.fail < 0
        if self.tm.shape[-2]:  # p² → t² = p²/l̄_ik²; margin = 1 − max |t|, one sqrt
            self.tm *= inv_a2
            margin = np.maximum.reduce(self.tm, axis=-2)
            np.sqrt(margin, out=margin)
            np.subtract(1.0, margin, out=margin)
        else:
            margin = np.ones(self.batch + (self.n,))
        complete = self.fail is None or bool(valid.all())
        if not complete:  # margins mean nothing where the linkage cannot be placed
            margin[~valid] = np.nan
        if strict and not complete:
            bad = np.argwhere(~valid)[0]
            b, i = tuple(int(v) for v in bad[:-1]), int(bad[-1])
            failed = names[int(self.fail[b + (i,)])]
            where = f" (batch index {b[0] if len(b) == 1 else b})" if b else ""
            raise LockupError(
                f"{lk.source}: the motion cycle locks up at sample {i}{where} "
                f"(motor angle {np.degrees(phi[i]):.3f}°): joint '{failed}' cannot be "
                f"placed, the triangle inequality fails",
                sample=i,
                angle=float(phi[i]),
                joint=failed,
            )
        return Motion(
            positions=_last_to(self.pos.view(float).reshape(self.batch + (self.J, self.n, 2))
                               .swapaxes(-1, -2), 3),
            angles=np.broadcast_to(phi, self.batch + (self.n,)).copy() if self.batch else phi,
            joint_names=names,
            valid=valid,
            margin=margin,
            triangle_joints=tuple(names[s.joint] for s in pl.triangles),
            jacobian=None if self.jac is None else _jacobian_view(self.jac),
            t2=self.tm,
            closing=closing,
        )


def _jacobian_view(cjac: np.ndarray) -> np.ndarray:
    """The real Jacobian B + (n, J, 2, J, 2) as a view of the complex storage
    B + (J_k, J_m, 2_b, n) (real and imaginary parts are the output coordinates)."""
    *batch, Jk, Jm, _, n = cjac.shape
    r = cjac.view(float).reshape(tuple(batch) + (Jk, Jm, 2, n, 2))
    nb = len(batch)
    return r.transpose(list(range(nb)) + [nb + 3, nb, nb + 4, nb + 1, nb + 2])


def _last_to(a: np.ndarray, k: int) -> np.ndarray:
    """View of `a` with its last axis (samples) moved to position −k (np.moveaxis, cheaper)."""
    nd = a.ndim
    axes = list(range(nd - k)) + [nd - 1] + list(range(nd - k, nd - 1))
    return a.transpose(axes)


def _rotation(m, phi: np.ndarray, uniform: bool, scale=1.0) -> np.ndarray:
    """scale·e^{iθ} of a motor's angle θ = λ(speed·φ_i + phase), complex, shape
    B + (n,) for a `scale` of shape B + (1,) (a complex constant, or 1).

    A uniform profile is built as e^{i(a+b)} = e^{ia}·e^{ib} from two tables of about √n
    entries (two correctly rounded factors: error of a few ulp, exact at φ = 0), which is
    an order of magnitude cheaper than n calls of cos and sin; the scale goes into the
    smaller table."""
    phase = np.radians(math.fmod(m.phase, 360.0))  # phase = 1e20 turns as its reduced value
    n = phi.shape[0]
    if not uniform or n < 1024:
        th = phi if (m.sign, m.speed, phase) == (1, 1.0, 0.0) else m.sign * (m.speed * phi + phase)
        z = np.empty(n, dtype=complex)
        np.cos(th, out=z.real)
        np.sin(th, out=z.imag)
        return z if isinstance(scale, float) else z * scale
    step = m.sign * m.speed * 2.0 * np.pi / n
    q = int(np.ceil(np.sqrt(n)))
    lo = np.exp(1j * step * np.arange(q))
    hi = np.exp(1j * (step * q * np.arange(-(-n // q)) + m.sign * phase)) * scale
    return (hi[..., :, None] * lo).reshape(hi.shape[:-1] + (-1,))[..., :n]


@dataclass(frozen=True)
class _Cols:
    """Sparsity of one joint's Jacobian row: x_k depends only on the x̄ of its ancestors
    (itself and the joints it is placed from, recursively), which lie in the column range
    `cols` (a slice of joint indices). Rows are complex, G[c, b] = ∂(x_k + i y_k)/
    ∂x̄_{cols.start + c, b}, computed over that range straight in the output (zeros
    elsewhere); `ck`, `ci`, `cj` are the positions of k, i, j in it."""

    cols: slice
    ck: int = 0
    ci: int = 0
    cj: int = 0


def _jac_layout(pl: Plan) -> dict[int, _Cols]:
    """The Jacobian sparsity of every joint (computed once per plan). A source's range
    lies inside its child's, so a child reads its sources' rows over its own range."""
    cached = pl.__dict__.get("_cols")
    if cached is not None:
        return cached
    span: dict[int, tuple[int, int]] = {}
    lay: dict[int, _Cols] = {}
    for s in pl.steps:
        k = s.joint
        lo = min([k] + [span[q][0] for q in s.sources])
        hi = max([k + 1] + [span[q][1] for q in s.sources])
        span[k] = (lo, hi)
        src = [q - lo for q in s.sources] + [0, 0]
        lay[k] = _Cols(slice(lo, hi), k - lo, *src[:2])
    object.__setattr__(pl, "_cols", lay)
    return lay


def _width(cols: slice) -> int:
    return cols.stop - cols.start


def _step_constants(lk: Linkage, pl: Plan, xbar: np.ndarray, own: bool) -> list:
    """Constants of every step for x̄ = `xbar`, each of shape B + (1,) (broadcast over
    samples) or B + (2, 1); then 1/l̄_ik² of every non-rigid triangle, B + (T, 1), with
    which the margins are finished in one pass. Computed for all steps of a rule at once
    (editing simulates many x̄); cached on the Linkage for its own x̄."""
    if own and "_consts" in lk.__dict__:
        return lk.__dict__["_consts"]
    z = xbar[..., 0] + 1j * xbar[..., 1]  # B + (J,)
    consts: list = [None] * len(pl.steps)

    def rule(kind, width: int) -> tuple[list[int], np.ndarray, list[np.ndarray]]:
        steps = [n for n, s in enumerate(pl.steps)
                 if (s.rule, s.rigid) == kind or s.rule == kind]
        cols = np.array([[pl.steps[n].joint, *pl.steps[n].sources] for n in steps],
                        dtype=np.intp).reshape(len(steps), width).T  # k, then the sources
        return steps, np.arange(len(steps)), [z[..., c] for c in cols]

    def at(a: np.ndarray, f: int) -> np.ndarray:
        return a[..., f:f + 1]

    steps, f, (zk,) = rule("fixed", 1)
    for n, q in zip(steps, f):
        consts[n] = {"z": at(zk, q)}
    steps, f, (zk, zj) = rule("motor", 2)
    d = zk - zj
    for n, q in zip(steps, f):
        consts[n] = {"zj": at(zj, q), "d": at(d, q)}
    steps, f, (zk, zi, zj) = rule(("triangle", True), 3)
    w = zj - zi
    c = (zk - zi) / w
    for n, q in zip(steps, f):
        consts[n] = {"w": at(w, q), "c": at(c, q)}
    steps, f, (zk, zi, zj) = rule(("triangle", False), 3)
    u, v = zk - zi, zk - zj
    a2, b2 = u.real ** 2 + u.imag ** 2, v.real ** 2 + v.imag ** 2  # l̄_ik², l̄_jk²
    a, b = np.sqrt(a2), np.sqrt(b2)
    lam = np.sign(((zj - zi).conjugate() * u).imag)  # orientation of (i, j, k) at x̄
    lam[lam == 0] = 1.0  # collinear start: keep the ccw branch
    K, thr = 0.5 * (a2 - b2), -_LOCK_TOL * a2
    nK, ha2 = -K, 0.5 * a2
    uh = np.stack((u.real / a, u.imag / a), -2)  # B + (2, T): ∂l̄_ik/∂x̄_k
    vh = np.stack((v.real / b, v.imag / b), -2)
    for n, q in zip(steps, f):
        consts[n] = {"a2": at(a2, q), "K": at(K, q), "lam": at(lam, q), "a": at(a, q),
                     "b": at(b, q), "thr": at(thr, q), "uh": at(uh, q), "vh": at(vh, q),
                     "nK": at(nK, q), "ha2": at(ha2, q)}
    # the triangles in plan order are these steps in order
    consts.append((1.0 / a2)[..., :, None] if len(steps) else None)
    if own:
        object.__setattr__(lk, "_consts", consts)
    return consts


def _evaluate(pl: Plan, consts: list, turned: dict, rots: list | None, sl: slice,
              out: _Out) -> None:
    """Place every joint on the samples `sl`, in plan order (and their Jacobians).

    Positions are complex x + iy, written straight into the output (sample axis last, so
    every joint's block is contiguous) and read back from there by later steps;
    temporaries live in a small workspace reused by every step."""
    m = sl.stop - sl.start
    pairs = _shared_pairs(pl)
    ws = np.empty((4,) + out.batch + (m,))
    cws = np.empty((2,) + out.batch + (m,), dtype=complex)
    npair = max(pairs.values(), default=(-1,))[0] + 1
    pws = [(np.empty(out.batch + (m,), dtype=complex), np.empty((2,) + out.batch + (m,)))
           for _ in range(npair)]
    x: dict[int, np.ndarray] = {}
    jac = None if out.jac is None else out.jac[..., sl]  # B + (J, J, 2, m), rows in place
    lay = _jac_layout(pl) if jac is not None else None
    t = 0
    for n, (s, c) in enumerate(zip(pl.steps, consts)):
        k = s.joint
        Z = out.pos[..., k, sl]
        if jac is not None:
            cols = lay[k]
            G = jac[..., k, cols.cols, :, :]  # k's row over its column range
        if s.rule == "fixed":
            Z[...] = c["z"]
            if jac is not None:
                G[..., cols.ck, :, :] = _E
        elif s.rule == "motor":
            np.add(turned[n][..., sl], c["zj"], out=Z)
            if jac is not None:
                _motor_jac(cols, rots[s.motor][sl], G)
        elif s.rigid:
            _rigid(c, x[s.sources[0]], x[s.sources[1]], Z, cws[0])
            if jac is not None:
                _rigid_jac(s, c, x, jac, cols, G)
        else:
            slot, fresh = pairs.get(n, (None, True))
            d, (l2, inv) = (cws[0], ws[:2]) if slot is None else pws[slot]
            bad, q = _cosines(c, x[s.sources[0]], x[s.sources[1]], Z,
                              out.tm[..., t, sl], d, l2, inv, fresh, cws[1], ws[2], ws[3])
            t += 1
            if bad is not None:
                out.lock(k, sl, bad)
            if jac is not None:
                _cosines_jac(s, c, q, jac, cols, G)
        x[k] = Z


def _shared_pairs(pl: Plan) -> dict[int, tuple[int, bool]]:
    """Triangles placed from the same joints (i, j) share d = x_j − x_i, l² and 1/l²: the
    first computes them into a buffer slot, the others read it. Maps step index to
    (slot, first use); computed once per plan."""
    cached = pl.__dict__.get("_pairs")
    if cached is not None:
        return cached
    uses: dict[tuple[int, ...], list[int]] = {}
    for n, s in enumerate(pl.steps):
        if s.rule == "triangle" and not s.rigid:
            uses.setdefault(s.sources, []).append(n)
    shared = [steps for steps in uses.values() if len(steps) > 1]
    out = {n: (slot, m == 0) for slot, steps in enumerate(shared) for m, n in enumerate(steps)}
    object.__setattr__(pl, "_pairs", out)
    return out


# -- fixed and motor rules -------------------------------------------------------------
# (positions: Z = x̄_k, and Z = e^{iθ}·(x̄_k − x̄_j) + x̄_j from the turned table, in
# `_evaluate`)


# the unit directions x̄_{m,0}, x̄_{m,1} as complex: ∂x_k/∂x̄_k of a fixed joint
_E = np.array([1.0, 1j])[:, None]


def _motor_jac(cols: _Cols, rot: np.ndarray, G: np.ndarray) -> None:
    """x_k = e^{iθ}(x̄_k − x̄_j) + x̄_j  ⇒  ∂x_k = e^{iθ} E_k + (1 − e^{iθ}) E_j, into G."""
    np.multiply(_E, rot, out=G[..., cols.ck, :, :])
    np.subtract(_E, G[..., cols.ck, :, :], out=G[..., cols.cj, :, :])


# -- triangle rule, evaluated as the rigid map of one plate ---------------------------


def _rigid(c: dict, zi, zj, Z, w) -> None:
    """x_k = x_i + c·(x_j − x_i) in complex arithmetic, c = (x̄_k − x̄_i)/(x̄_j − x̄_i): the
    triangle rule with l_ij = l̄_ij, exact for collinear joints (no arccos at t = ±1).
    `w` is complex workspace."""
    np.subtract(zj, zi, out=w)
    np.multiply(w, c["c"], out=Z)
    Z += zi


def _rigid_jac(s: Step, c: dict, x: dict, jac: np.ndarray, cols: _Cols, G: np.ndarray) -> None:
    """∂x_k = G_i + c (G_j − G_i) + (z/w)(E_k − E_i) − (zc/w)(E_j − E_i) in complex
    arithmetic, where z = x_j − x_i and w = x̄_j − x̄_i; into G."""
    i, j = s.sources
    _linear(jac, i, j, c["c"], None, cols, G)
    mv = (x[j] - x[i]) / c["w"]
    Tv, Tw = _E * mv[..., None, :], _E * (mv * -c["c"])[..., None, :]  # B + (2, m)
    G[..., cols.ck, :, :] += Tv
    G[..., cols.ci, :, :] -= Tv + Tw
    G[..., cols.cj, :, :] += Tw


def _linear(jac: np.ndarray, i: int, j: int, al, be, cols: _Cols, G: np.ndarray) -> None:
    """G = G_i + α W + β W̄ with W = G_j − G_i over k's column range (α, β complex
    B + (m,) or constants; β None for 0): the general real-linear map of the plane is
    z ↦ αz + βz̄. The sources' rows are zero outside their own (smaller) ranges."""
    Gi, Gj = jac[..., i, cols.cols, :, :], jac[..., j, cols.cols, :, :]
    W = np.subtract(Gj, Gi)
    np.multiply(W, _bc(al), out=G)
    if be is not None:
        np.conjugate(W, out=W)
        W *= _bc(be)
        G += W
    G += Gi


def _bc(v) -> np.ndarray:
    """A B + (m,) sample array (or B + (1,) constant) shaped to broadcast against
    B + (J, 2, m)."""
    return np.asarray(v)[..., None, None, :]


# -- triangle rule (law of cosines) ----------------------------------------------------


def _cosines(c: dict, zi, zj, Z, M, d, l2, inv, fresh: bool, w, tmp, hl):
    """x_k = x_i + (p/l) d + λ (h/l) d⊥, d = x_j − x_i: the triangle rule R(λφ)·f·d with
    f = l̄_ik/l_ij, t = cos φ = p/l̄_ik, p = (l² + l̄_ik² − l̄_jk²)/(2l), h = l̄_ik sin φ;
    in complex arithmetic x_k = x_i + d·(p/l + iλh/l).

    Writes Z and p² = (t·l̄_ik)² into M (the margin 1 − |t| is finished for all
    triangles at once in `_Out.motion`). d (complex), l² and 1/l² go to the arrays `d`,
    `l2`, `inv` (computed there unless `fresh` is false: another triangle on the same
    joints did); `w` (complex), `tmp` and `hl` are workspace. Returns the samples where
    the triangle cannot close (or None), and (d, 1/l², ω) for the Jacobian."""
    if fresh:
        np.subtract(zj, zi, out=d)
        np.multiply(d.real, d.real, out=l2)
        l2 += np.multiply(d.imag, d.imag, out=tmp)
        np.divide(1.0, l2, out=inv)
    pl, lhl = w.real, w.imag
    np.multiply(inv, c["K"], out=pl)
    pl += 0.5  # p / l
    np.multiply(inv, c["a2"], out=hl)
    bad = None
    hl -= np.multiply(pl, pl, out=tmp)  # (h / l)²
    np.multiply(tmp, l2, out=M)  # p²
    if not hl.min() >= 0.0:  # negative, or NaN from an undefined source joint
        bad = hl < np.divide(c["thr"], l2)
        hl[(hl < 0.0) & ~bad] = 0.0  # rounding at t = ±1, not a lock-up
        bad = bad if bad.any() else None
    lam = c["lam"]
    np.sqrt(hl, out=lhl)  # h / l; NaN where the triangle cannot close
    if lam.size > 1:
        lhl *= lam
    elif lam.flat[0] < 0:  # one design: λ = ±1 (a negation, not a multiplication)
        np.negative(lhl, out=lhl)
    np.multiply(d, w, out=Z)
    Z += zi
    return bad, (d, inv, w)


def _cosines_jac(s: Step, c: dict, q: list, jac: np.ndarray, cols: _Cols, G: np.ndarray) -> None:
    """Chain rule in complex arithmetic: x_k = x_i + d·ω(l, a, b), ω = p/l + iλh/l,
    l = |d|, d = x_j − x_i, a = l̄_ik, b = l̄_jk. With ω_l = ∂ω/∂l,
    ∂x_k = G_i + α W + β W̄, W = G_j − G_i, α = ω + l ω_l/2, β = d² ω_l/(2l),
    plus d ∂ω/∂a ∂a/∂x̄ + d ∂ω/∂b ∂b/∂x̄ on the columns of i, j, k, where
    l ω_l/2 = (−K + i(2Kp/l − a²)/(2λh/l))/l², ∂ω/∂a = (a/l²)(1 + i(1 − p/l)/(λh/l)),
    ∂ω/∂b = (b/l²)(−1 + i(p/l)/(λh/l)), K = (a² − b²)/2 (see README); into G."""
    i, j = s.sources
    d, inv, w = q  # d, 1/l² and ω from _cosines
    pl, lhl = w.real, w.imag  # p/l, λh/l
    rl = 1.0 / lhl
    K = c["K"]
    s_ = np.empty_like(w)  # l ω_l / 2
    np.multiply(inv, c["nK"], out=s_.real)
    tmp = K * pl
    tmp -= c["ha2"]
    tmp *= rl
    np.multiply(tmp, inv, out=s_.imag)
    al = np.add(w, s_)
    u = d * inv  # d / l²
    be = u * d
    be *= s_
    _linear(jac, i, j, al, be, cols, G)
    v = u * rl
    v *= 1j  # i d / (l² λh/l)
    vp = v * pl
    Ta = u + v  # ∂x_k/∂a = a (u + v (1 − p/l)), B + (m,)
    Ta -= vp
    Ta *= c["a"]
    Tb = np.subtract(vp, u)  # ∂x_k/∂b = b (−u + v p/l)
    Tb *= c["b"]
    Ua = Ta[..., None, :] * c["uh"]  # ∂x_k/∂a ⊗ ∂a/∂x̄_k, B + (2, m)
    Ub = Tb[..., None, :] * c["vh"]
    G[..., cols.ck, :, :] += Ua + Ub
    G[..., cols.ci, :, :] -= Ua
    G[..., cols.cj, :, :] -= Ub
