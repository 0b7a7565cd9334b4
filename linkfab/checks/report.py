"""The 3D check's results: each collision, each pair's least clearance and certificate,
and the whole report with its text (`summary`) and JSON (`to_dict`) forms."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# -- report ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Collision:
    """Two parts that overlap (or touch) at one sample.

    Attributes:
        a, b: part names.
        sample: the motion sample index.
        angle: the motor angle φ of that sample, degrees.
        volume: intersection volume, mm³ (0 for a contact).
        gap: the gap, mm (0 when they overlap).
        kind: "overlap" (volume > VOLUME_TOL) or "contact" (gap < contact).
    """

    a: str
    b: str
    sample: int
    angle: float
    volume: float
    gap: float
    kind: str

    def __str__(self) -> str:
        return self.text()

    def text(self) -> str:
        what = (f"overlap {self.volume:.4g} mm³" if self.kind == "overlap"
                else f"contact (gap {self.gap:.4g} mm)")
        return f"'{self.a}' and '{self.b}' at sample {self.sample} (φ = {self.angle:.1f}°): {what}"

    def to_dict(self) -> dict:
        return {"a": self.a, "b": self.b, "sample": self.sample, "angle": round(self.angle, 6),
                "volume": round(self.volume, 6), "gap": round(self.gap, 6), "kind": self.kind}


@dataclass(frozen=True)
class PairResult:
    """One tested pair over the cycle.

    Attributes:
        a, b: part names (in part order).
        relation: "hole" (a pin, shaft or spacer in a hole of the other part at its
            joint: must show the clearance) or "free".
        clearance: the smallest gap found, mm (0 when they collide); when `exact` is
            False no pose came within `search` and this is the box lower bound.
        sample: the sample of `clearance`.
        exact: whether `clearance` was measured by manifold3d (min_gap / volume).
        bound: certified lower bound of the gap over every tested pose, mm.
        collisions: number of colliding samples.
        exact_tests: number of manifold3d tests made for this pair.
        method: how the poses were covered: "boxes" (apart at every pose by the broad
            phase), "static" (the relative pose never changes: one test), "envelope"
            (revolution envelope), "poses" (exact tests with displacement bounds).
    """

    a: str
    b: str
    relation: str
    clearance: float
    sample: int
    exact: bool
    bound: float
    collisions: int
    exact_tests: int
    method: str

    def to_dict(self) -> dict:
        return {"a": self.a, "b": self.b, "relation": self.relation,
                "clearance": round(self.clearance, 6), "sample": self.sample,
                "exact": self.exact, "bound": round(self.bound, 6),
                "collisions": self.collisions, "exact_tests": self.exact_tests,
                "method": self.method}


@dataclass(frozen=True, eq=False)
class InterferenceReport:
    """The result of `check_interference`.

    Attributes:
        design: the design's name.
        source: its file.
        parts: part names, in part order.
        samples: the tested motion samples, shape (m,).
        angles: their motor angles φ, degrees, shape (m,).
        pairs: every tested pair, in part order.
        attached: pairs fastened together and not tested (a motor shaft in its crank's
            D-hole; a pin's hardware and the parts at its joint), as (a, b).
        collisions: every colliding (pair, sample), by sample then pair.
        pair_poses: tested pairs × poses.
        exact_tests: manifold3d tests made (the rest were covered by bounds).
        seconds: wall time of the check (meshing included).
        mesh_seconds: of which meshing.
        prepare_seconds: time to simulate, layer and make the parts first (when given
            a Linkage; ~0 for a BuildResult).
        settings: tolerances used (angular_tolerance, tolerance, search, resolution,
            contact, volume_tol, jobs).
        repaired: parts whose tessellation trimesh repaired.
        note: how the parts were obtained when it is not the plain pipeline (e.g. the
            pinned stack checked although the layering refused it), else "".
    """

    design: str
    source: str
    parts: tuple[str, ...]
    samples: np.ndarray
    angles: np.ndarray
    pairs: tuple[PairResult, ...]
    attached: tuple[tuple[str, str], ...]
    collisions: tuple[Collision, ...]
    pair_poses: int
    exact_tests: int
    seconds: float
    mesh_seconds: float
    prepare_seconds: float = 0.0
    settings: dict = field(default_factory=dict)
    repaired: tuple[str, ...] = ()
    note: str = ""

    @property
    def ok(self) -> bool:
        """True when no two parts collide at any tested pose."""
        return not self.collisions

    @property
    def first(self) -> Collision | None:
        """The first collision (smallest sample, then part order), or None."""
        return self.collisions[0] if self.collisions else None

    @property
    def rate(self) -> float:
        """Pairs × poses tested per second."""
        return self.pair_poses / self.seconds if self.seconds > 0 else math.inf

    def pair(self, a: str, b: str) -> PairResult:
        """The result of pair {a, b} (KeyError if it was not tested)."""
        for p in self.pairs:
            if {p.a, p.b} == {a, b}:
                return p
        raise KeyError((a, b))

    def tightest(self, k: int = 5) -> list[PairResult]:
        """The k pairs of least clearance."""
        return sorted(self.pairs, key=lambda p: (p.clearance, p.a, p.b))[:k]

    def summary(self) -> str:
        """A few lines for the terminal."""
        m = len(self.samples)
        lines = [(
            f"{self.design}: {len(self.parts)} parts, {len(self.pairs)} pairs x {m} poses = "
            f"{self.pair_poses} pair-poses in {self.seconds:.2f} s "
            f"({self.rate:,.0f} pair-poses/s; {self.exact_tests} exact manifold3d tests, "
            f"meshing {self.mesh_seconds:.2f} s)"
        )]
        if self.collisions:
            pairs = {(c.a, c.b) for c in self.collisions}
            lines.append(f"COLLISION: {self.collisions[0].text()}")
            lines.append(f"  {len(self.collisions)} colliding pair-poses in {len(pairs)} pairs:")
            for a, b in sorted(pairs, key=lambda ab: self.parts.index(ab[0]))[:10]:
                cs = [c for c in self.collisions if (c.a, c.b) == (a, b)]
                worst = max(cs, key=lambda c: c.volume)
                what = (f"largest overlap {worst.volume:.4g} mm³ at sample {worst.sample}"
                        if worst.volume > 0 else "in contact")
                lines.append(f"    {a} / {b}: {len(cs)} samples, first {cs[0].sample}, {what}")
        else:
            lines.append("no collisions")
        free = [p for p in self.pairs if p.relation == "free"]
        if free:
            p = min(free, key=lambda p: p.clearance)
            sign = "" if p.exact else ">= "
            lines.append(f"least clearance of parts not joined at a pin: {p.a} / {p.b}: "
                         f"{sign}{p.clearance:.4f} mm at sample {p.sample}")
        lines.append("least clearances:")
        for p in self.tightest(5):
            rel = " (in hole)" if p.relation == "hole" else ""
            sign = "" if p.exact else ">= "
            lines.append(f"    {p.a} / {p.b}{rel}: {sign}{p.clearance:.4f} mm at sample "
                         f"{p.sample} (bound {p.bound:.4f})")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready dict (what `linkfab check --json` writes and report.json embeds)."""
        return {
            "checked": True,
            "ok": self.ok,
            "design": self.design,
            "source": self.source,
            "parts": list(self.parts),
            "samples": [int(s) for s in self.samples],
            "poses": len(self.samples),
            "pairs_tested": len(self.pairs),
            "pair_poses": self.pair_poses,
            "exact_tests": self.exact_tests,
            "seconds": round(self.seconds, 4),
            "mesh_seconds": round(self.mesh_seconds, 4),
            "prepare_seconds": round(self.prepare_seconds, 4),
            "pair_poses_per_second": round(self.rate, 1),
            "settings": dict(self.settings),
            "repaired": list(self.repaired),
            "note": self.note,
            "attached": [list(ab) for ab in self.attached],
            "min_clearance": (None if not self.pairs else
                              self.tightest(1)[0].to_dict()),
            "collisions": [c.to_dict() for c in self.collisions],
            "pairs": [p.to_dict() for p in self.pairs],
        }


