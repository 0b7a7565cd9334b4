"""Link-length coordinates of the free joints: the second set of step directions the
solver tries beside plain joint moves.

A free joint k that a triangle rule places from joints i and j is described by its two
link lengths (l̄_ik, l̄_jk) on its side of i→j (a joint of a rigid plate that is nearly
collinear by its coordinates in the frame of i→j, which stay defined there); other
free joints by x̄_k. In these coordinates a step that changes one link keeps the
others: far closer to how the motion depends on the design than a joint move, which
changes every link at that joint at once. On the ±5 % Jansen recovery the solver, trying
both at each iteration, reaches 0.01 mm in about half the iterations of steps over x̄
alone.

The slots are those of z (two per free joint, in joint order; the enclosure's box
variables stay as they are), so a step p → p + δ maps back to z by `z_of` and the
Jacobian over p is J_z · `dz(z)`.
"""

from __future__ import annotations

import numpy as np

from linkfab.model.plan import plan

RIGID_LENGTHS = 0.1  # a plate's height over i→j (relative) above which lengths are used
_ROT = np.array([[0.0, -1.0], [1.0, 0.0]])  # e⊥ = R e


class LengthCoordinates:
    """p ↔ z for the free joints of an edit (see the module). `active`: whether any free
    joint is placed by a triangle (otherwise p = z and the solver skips these steps)."""

    def __init__(self, scope):
        lk = scope.linkage
        self.nf, self.V = scope.nf, scope.V
        slot = {int(k): 2 * a for a, k in enumerate(scope.free)}
        self.slot = slot
        self.steps = []  # (k, kind, i, j, side, slot of k or -1) in plan order
        x = lk.initial
        for s in plan(lk).steps:
            k = s.joint
            a = slot.get(k, -1)
            if s.rule == "triangle":
                i, j = s.sources
                u, v = x[j] - x[i], x[k] - x[i]
                side = 1.0 if u[0] * v[1] - u[1] * v[0] >= 0 else -1.0
                # a rigid plate far from collinear by its lengths too, else by its frame
                h = abs(u[0] * v[1] - u[1] * v[0]) / max(float(u @ u), 1e-300)
                kind = "rigid" if s.rigid and h < RIGID_LENGTHS else "lengths"
                self.steps.append((k, kind if a >= 0 else "fixed", i, j, side, a))
            else:
                self.steps.append((k, "cartesian" if a >= 0 else "fixed", -1, -1, 0.0, a))
        self.active = any(st[1] in ("rigid", "lengths") for st in self.steps)
        self.free = scope.free

    def p_of(self, z: np.ndarray, x: np.ndarray) -> np.ndarray:
        """p for z (V,) whose design is x̄ = `x` (J, 2)."""
        p = np.array(z, float)
        for k, kind, i, j, _, a in self.steps:
            if kind == "lengths":
                p[a] = np.hypot(*(x[k] - x[i]))
                p[a + 1] = np.hypot(*(x[k] - x[j]))
            elif kind == "rigid":
                d = x[j] - x[i]
                e = d / np.hypot(*d)
                w = x[k] - x[i]
                p[a], p[a + 1] = w @ e, w @ (_ROT @ e)
        return p

    def z_of(self, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        """z for p (B + (V,)), the joints that are not free as in the design x̄ = `x`
        (J, 2); rows whose lengths do not close a triangle are NaN."""
        p = np.asarray(p, float)
        x = np.array(np.broadcast_to(x, p.shape[:-1] + x.shape))
        out = np.array(p)
        with np.errstate(invalid="ignore", divide="ignore"):
            for k, kind, i, j, side, a in self.steps:
                if kind == "fixed":
                    continue
                if kind == "cartesian":
                    x[..., k, :] = p[..., a : a + 2]
                    continue
                d = x[..., j, :] - x[..., i, :]
                L = np.hypot(d[..., 0], d[..., 1])[..., None]
                e = d / L
                n = e @ _ROT.T
                if kind == "rigid":
                    s, t = p[..., a : a + 1], p[..., a + 1 : a + 2]
                else:
                    ri, rj = p[..., a : a + 1], p[..., a + 1 : a + 2]
                    s = (ri * ri - rj * rj + L * L) / (2.0 * L)
                    t = side * np.sqrt(ri * ri - s * s)  # NaN: the triangle does not close
                x[..., k, :] = x[..., i, :] + s * e + t * n
                out[..., a : a + 2] = x[..., k, :]
        return out

    def dz(self, x: np.ndarray) -> np.ndarray:
        """∂z/∂p at the design x̄ = `x` (J, 2), shape (V, V): forward mode through the
        plan's steps."""
        J = len(x)
        D = np.zeros((J, 2, self.V))
        for k, kind, i, j, _, a in self.steps:
            if kind == "fixed":
                continue
            if kind == "cartesian":
                D[k, 0, a] = D[k, 1, a + 1] = 1.0
                continue
            if kind == "lengths":
                # |x_k − x_i|² = l_ik², |x_k − x_j|² = l_jk², differentiated
                ui, uj = x[k] - x[i], x[k] - x[j]
                M = np.stack([ui, uj])
                rhs = np.stack([ui @ D[i], uj @ D[j]])
                rhs[0, a] += np.hypot(*ui)
                rhs[1, a + 1] += np.hypot(*uj)
                D[k] = np.linalg.solve(M, rhs)
            else:  # x_k = x_i + s e + t R e, e = d / |d|
                d = x[j] - x[i]
                L = np.hypot(*d)
                e = d / L
                w = x[k] - x[i]
                s, t = w @ e, w @ (_ROT @ e)
                de = (np.eye(2) - np.outer(e, e)) / L @ (D[j] - D[i])  # (2, V)
                D[k] = D[i] + s * de + t * (_ROT @ de)
                D[k, :, a] += e
                D[k, :, a + 1] += _ROT @ e
        out = np.eye(self.V)
        out[: self.nf] = D[self.free].reshape(self.nf, self.V)
        return out
