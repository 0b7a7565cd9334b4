"""Cycle check: the motion completes, and keeps a margin from singular configurations,
at the samples and between them (`check_between`)."""

from __future__ import annotations

import math

import numpy as np

from linkfab.errors import LockupError, MarginError
from linkfab.kinematics.motion import Motion, simulate
from linkfab.kinematics.summary import cycle_summary
from linkfab.model.design import Linkage
from linkfab.model.plan import plan

BETWEEN_STEP = math.radians(0.5)
"""Largest motor-angle step of the check between samples: every sampling step (and the
closing step of a closed cycle) is split so that no motor turns more than this."""

DEFAULT_MIN_MARGIN = 0.002
"""Smallest 1 − |t| accepted for fabrication: about 3.6° from a folded triangle, where a
part made a little off size could lock the linkage or flip it to another branch."""


def check_cycle(linkage: Linkage, motion: Motion, *, min_margin: float = DEFAULT_MIN_MARGIN) -> dict:
    """Verify that the cycle of one design is complete and never within `min_margin` of
    a singular configuration.

    Args:
        linkage: the design; motion: its Motion (single design, any samples).
        min_margin: the smallest acceptable 1 − |t| over every non-rigid triangle.
    Returns:
        The cycle summary (`kinematics.summary.CycleReport`), with "min_margin_required".
    Raises:
        LockupError: a sample where a triangle cannot close (the first one).
        MarginError: the smallest margin is below `min_margin` (names sample and joint).
    """
    s = cycle_summary(linkage, motion)
    if not s["complete"]:
        la = s["locks_at"]
        i = la["sample"]
        joint = la["joints"][0] if la["joints"] else "?"
        raise LockupError(
            f"{linkage.source}: the motion cycle locks up at sample {i} "
            f"(motor angle {la['angle_deg']:.3f}°): joint '{joint}' cannot be placed",
            sample=i, angle=float(np.radians(la["angle_deg"])), joint=joint,
        )
    mm = s["min_margin"]
    if mm is not None and mm["value"] < min_margin:
        raise MarginError(
            f"{linkage.source}: the motion passes within 1-|t| = {mm['value']:.3g} of a "
            f"singular configuration at sample {mm['sample']} (motor angle "
            f"{mm['angle_deg']:.2f}°), joint '{mm['joint']}'; at least {min_margin:g} is "
            f"required (lower it with --min-margin if intended)",
            sample=mm["sample"], angle=float(np.radians(mm["angle_deg"])), joint=mm["joint"],
            margin=mm["value"], min_margin=min_margin,
        )
    check_between(linkage, motion, min_margin=min_margin)
    s["min_margin_required"] = min_margin
    return s


def check_between(linkage: Linkage, motion: Motion, *, min_margin: float = 0.0) -> None:
    """Check the motion between its samples: each step, the closing one of a closed cycle
    included (with one sample, the whole turn), is split into steps of at most
    BETWEEN_STEP of motor angle and those poses are evaluated too.

    Raises:
        LockupError: the linkage locks up between two samples (names them, the angle, the
            joint); MarginError: it passes there within `min_margin` of singular.
    """
    phi = np.asarray(motion.angles, float)
    if phi.ndim != 1 or not linkage.motors or not len(phi):
        return
    ends = np.append(phi[1:], phi[-1] + motion.closing) if motion.closing is not None else phi[1:]
    start = phi[: len(ends)]
    turn = max(abs(m.speed) for m in linkage.motors)
    parts = np.ceil(np.abs(ends - start) * turn / BETWEEN_STEP).astype(np.int64)
    if not len(parts) or parts.max() <= 1:
        return
    step = np.repeat(np.arange(len(parts)), np.maximum(parts - 1, 0))
    first = np.cumsum(np.maximum(parts - 1, 0)) - np.maximum(parts - 1, 0)
    k = np.arange(len(step)) - first[step] + 1  # 1 .. parts-1 within each step
    between = start[step] + (ends - start)[step] * k / parts[step]
    m = simulate(linkage, angles=between, strict=False)
    n = len(phi)
    between_of = (lambda i: "in the turn from sample 0 back to itself") if n == 1 else (
        lambda i: f"between samples {i} and {(i + 1) % n}")
    if not m.complete:
        q = int(np.argmin(m.valid))
        i = int(step[q])
        joint = _failed_joint(linkage, m, q)
        raise LockupError(
            f"{linkage.source}: the motion cycle locks up {between_of(i)} (motor angle "
            f"{math.degrees(between[q]):.3f}°): joint '{joint}' cannot be placed",
            sample=i, angle=float(between[q]), joint=joint,
        )
    if min_margin > 0 and m.triangle_margins.shape[-1]:
        tm = m.triangle_margins
        q, t = np.unravel_index(int(np.nanargmin(tm)), tm.shape)
        if tm[q, t] < min_margin:
            i = int(step[q])
            joint = m.triangle_joints[t]
            raise MarginError(
                f"{linkage.source}: {between_of(i)} (motor angle "
                f"{math.degrees(between[q]):.2f}°) the motion passes within 1-|t| = "
                f"{tm[q, t]:.3g} of a singular configuration, joint '{joint}'; at least "
                f"{min_margin:g} is required (lower it with --min-margin if intended)",
                sample=i, angle=float(between[q]), joint=joint, margin=float(tm[q, t]),
                min_margin=min_margin,
            )


def _failed_joint(linkage: Linkage, m: Motion, q: int) -> str:
    """The first joint (in plan order) left undefined at sample q of `m`."""
    bad = ~np.isfinite(m.positions[q]).all(axis=-1)
    for st in plan(linkage).steps:
        if bad[st.joint]:
            return linkage.joint_names[st.joint]
    return "?"
