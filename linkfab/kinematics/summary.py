"""What a motion cycle shows, as results that own their forms: `CycleReport` (complete or
where it locks, the least margin and where, each trace's box and stride, the gait) with
`to_dict()` (report.json's "cycle", `linkfab simulate --json`'s "summary") and
`summary()` (the text `linkfab simulate` prints), and the trajectories as JSON and CSV."""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from linkfab.kinematics.gait import Gait, gait, ground_phase
from linkfab.kinematics.motion import Motion
from linkfab.model.design import Linkage
from linkfab.model.plan import plan


def trace_stats(m: Motion, joint: str, foot: bool = True) -> dict:
    """Bounding box and stride of one joint's path (a single design).

    The stride is the horizontal extent of the path's ground phase, and None when the path
    has none (it is not a foot: a straight-line or rocking trace): `kinematics.gait.
    ground_phase` decides, the same test the gait analysis uses; a tool's point
    (`foot=False`) draws and has none.
    """
    p = m.joint(joint)
    q = p[np.all(np.isfinite(p), axis=-1)]
    if len(q) == 0:
        return {"joint": joint, "bbox": None, "stride": None}
    lo, hi = q.min(axis=0), q.max(axis=0)
    ph = ground_phase(p, joint, m.closing is not None) if foot else None
    return {
        "joint": joint,
        "bbox": {"min": lo.tolist(), "max": hi.tolist(), "size": (hi - lo).tolist()},
        "stride": None if ph is None else ph.stride,
    }


def lockup(lk: Linkage, m: Motion) -> tuple[int, int | None, tuple[str, ...]] | None:
    """Where a single design's motion locks up, or None when the cycle completes.

    Returns:
        (sample, shown, joints): the first invalid sample i; the last valid sample before
        it, i − 1 (None when i = 0); and the joints that cannot be
        placed there: the triangles that fail to close from placed sources (the cause,
        not the joints placed from them), in plan order.
    """
    if m.complete:
        return None
    i = int(np.argmin(m.valid))
    shown = i - 1 if i > 0 else None
    ok = np.isfinite(m.positions[i]).all(axis=-1)
    roots = tuple(
        lk.joint_names[s.joint]
        for s in plan(lk).triangles
        if not ok[s.joint] and all(ok[q] for q in s.sources)
    )
    if not roots:  # placed, but a redundant length fails (over-constrained): name the joints
        roots = tuple(n for n, good in zip(lk.joint_names, ok) if not good)
    return i, shown, roots


@dataclass(frozen=True)
class CycleReport:
    """The motion cycle of one design, summarised.

    Attributes:
        design, source: the design's name and file.
        samples: n. complete: whether every sample is valid.
        locks_at: None, or {"sample", "angle_deg", "joints"} of the first invalid sample.
        min_margin: None (no triangle can lock), or {"value", "sample", "angle_deg",
            "joint"}: the least 1 − |t| over the valid samples.
        traces: per trace joint, {"joint", "bbox", "stride"} (`trace_stats`).
        rules: the plan's rule counts; order: its order in words.
        joints, components, motors: the design's counts.
        gait: the walking analysis, or None when no trace is a foot.
    """

    design: str
    source: str
    samples: int
    complete: bool
    locks_at: dict | None
    min_margin: dict | None
    traces: tuple[dict, ...]
    rules: dict
    order: tuple[str, ...]
    joints: int
    components: int
    motors: int
    gait: Gait | None

    @classmethod
    def of(cls, lk: Linkage, m: Motion) -> CycleReport:
        locks = None
        if not m.complete:
            i = int(np.argmin(m.valid))
            bad = ~np.isfinite(m.positions[i]).all(axis=-1)
            locks = {"sample": i, "angle_deg": float(np.degrees(m.angles[i])),
                     "joints": [n for n, b in zip(m.joint_names, bad) if b]}
        tm = np.where(np.isfinite(m.triangle_margins), m.triangle_margins, np.inf)
        least = None
        if tm.size and np.isfinite(tm).any():  # over the valid samples only
            i, t = np.unravel_index(np.argmin(tm), tm.shape)
            least = {"value": float(tm[i, t]), "sample": int(i),
                     "angle_deg": float(np.degrees(m.angles[i])), "joint": m.triangle_joints[t]}
        tools = {t.joint for t in lk.tools}
        pl = plan(lk)
        return cls(lk.name, str(lk.source), m.samples, m.complete, locks, least,
                   tuple(trace_stats(m, t, t not in tools) for t in lk.motion.trace),
                   pl.rule_counts(), tuple(pl.describe()), len(lk.joint_names),
                   len(lk.components), len(lk.motors), gait(lk, m))

    def to_dict(self) -> dict:
        """report.json's "cycle": completeness, lock-up, least margin, the traces."""
        out: dict = {"samples": self.samples, "complete": self.complete}
        if self.locks_at is not None:
            out["locks_at"] = dict(self.locks_at)
        out["min_margin"] = None if self.min_margin is None else dict(self.min_margin)
        out["traces"] = [dict(t) for t in self.traces]
        return out

    def summary(self) -> str:
        """The text `linkfab simulate` prints."""
        rc = self.rules
        lines = [
            f"{self.design} ({self.source})",
            (f"  joints: {self.joints}  components: {self.components}  "
             f"motors: {self.motors}  samples: {self.samples}"),
            (f"  rules: {rc['fixed']} fixed, {rc['motor']} motor, {rc['triangle']} triangle, "
             f"{rc['rigid']} rigid (triangle within a plate)"),
            "  order: " + ", ".join(self.order),
        ]
        if self.complete:
            lines.append("  cycle: complete")
        else:
            la = self.locks_at
            lines.append(f"  cycle: LOCKS UP at sample {la['sample']} ({la['angle_deg']:.2f}°): "
                         f"cannot place {', '.join(la['joints'])}")
        mm = self.min_margin
        if mm:
            lines.append(f"  min margin 1-|t|: {mm['value']:.4f} at sample {mm['sample']} "
                         f"({mm['angle_deg']:.2f}°), joint {mm['joint']}")
        else:
            lines.append("  min margin 1-|t|: none (no triangle can lock)")
        for t in self.traces:
            if t["bbox"] is None:
                lines.append(f"  trace {t['joint']}: undefined")
                continue
            (x0, y0), (x1, y1) = t["bbox"]["min"], t["bbox"]["max"]
            lines.append(
                f"  trace {t['joint']}: x [{x0:.2f}, {x1:.2f}]  y [{y0:.2f}, {y1:.2f}]  "
                f"size {x1 - x0:.2f} x {y1 - y0:.2f} mm"
                + ("" if t["stride"] is None else f"  stride {t['stride']:.2f} mm (ground phase)"))
        if self.gait is not None:
            lines.append(self.gait.summary())
        return "\n".join(lines)


def cycle_summary(lk: Linkage, m: Motion) -> dict:
    """Machine-readable cycle summary (`CycleReport.to_dict`)."""
    return CycleReport.of(lk, m).to_dict()


def simulate_summary(lk: Linkage, m: Motion) -> str:
    """The text `linkfab simulate` prints (`CycleReport.summary`)."""
    return CycleReport.of(lk, m).summary()


def _json_array(a: np.ndarray) -> list:
    """Nested lists of floats, NaN as None (JSON has no NaN), without a loop per value."""
    out = np.asarray(a, dtype=float).astype(object)
    out[~np.isfinite(np.asarray(a, dtype=float))] = None
    return out.tolist()


def motion_dict(lk: Linkage, m: Motion) -> dict:
    """JSON-ready trajectories (NaN written as null), with the cycle's summary and gait."""
    rep = CycleReport.of(lk, m)
    return {
        "design": lk.name,
        "source": lk.source,
        "joint_names": list(m.joint_names),
        "angles_deg": np.degrees(m.angles).tolist(),
        "valid": m.valid.tolist(),
        "margin": _json_array(m.margin),
        "positions": {n: _json_array(m.positions[:, k]) for k, n in enumerate(m.joint_names)},
        "summary": rep.to_dict(),
        "gait": None if rep.gait is None else rep.gait.to_dict(),
    }


def motion_csv(lk: Linkage, m: Motion) -> str:
    """One row per sample: sample, angle_deg, valid, margin, then x and y of every joint
    (15 significant digits; an undefined value is an empty field)."""
    cols = ["sample", "angle_deg", "valid", "margin"]
    cols += [f"{n}_{c}" for n in m.joint_names for c in ("x", "y")]
    data = np.column_stack([
        np.arange(m.samples), np.degrees(m.angles), m.valid.astype(int), m.margin,
        m.positions.reshape(m.samples, -1),
    ])
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.15g", delimiter=",", header=",".join(cols), comments="")
    return buf.getvalue().replace("nan", "")
