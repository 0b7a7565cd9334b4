"""The 3D layered assembly for report pages: every part and every piece of hardware meshed
once (`fabrication.meshes.mesh_part`, the meshes the interference check tests), placed per
pose by rigid transforms (`checks.interference.part_transforms`), and the least clearance
between parts at every pose.

The page gets each mesh once and per pose four numbers a part (cos, sin, tx, ty of its
rotation about z and its translation), not a mesh per pose.

Least clearance per pose, from the interference check's report and the same meshes:
- a pin, shaft or spacer in a hole at its joint (relation "hole") stays coaxial with the
  hole over the whole cycle, and a pair whose relative pose never changes ("static") has
  one gap: both keep, at every pose, the clearance the check measured;
- any other pair is two prisms (every part is a flat convex outline, or a cylinder,
  extruded along z; a hole only ever holds its own joint's pin): their gap at a pose is
  sqrt(d_xy² + d_z²), d_xy the distance of the convex hulls of their meshes in the plane
  and d_z that of their z ranges, vectorised over poses. Pairs whose certified lower
  bound over the cycle (`PairResult.bound`) exceeds the least clearance already found at
  every pose cannot be the least anywhere and are skipped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from linkfab.checks.interference import part_transforms
from linkfab.fabrication.meshes import mesh_part
from linkfab.model.design import Linkage
from linkfab.model.geometry import convex_hull, polygon_distance
from linkfab.present.scene import LAYER_COLOURS, hex_colour

PIN_COLOUR = (150, 150, 150)
HEAD_COLOUR = (70, 70, 70)
NUT_COLOUR = (105, 105, 105)
HOT = (230, 0, 0)
FAINT = (200, 200, 200)


def part_colour(part: Any) -> tuple[int, int, int]:
    """A flat part's layer colour (the colours of `linkfab animate`); pins and shafts
    steel grey, bolt heads dark and nuts mid grey."""
    if part.kind == "hardware":
        return HEAD_COLOUR if str(part.name).startswith("head-") else NUT_COLOUR
    if part.kind in ("pin", "shaft"):
        return PIN_COLOUR
    return LAYER_COLOURS[int(part.layer) % len(LAYER_COLOURS)]


def meshes(parts: Sequence[Any]) -> list:
    """Every part meshed once, as the interference check meshes it (`PartMesh`)."""

    return [mesh_part(p) for p in parts]


def transforms(lk: Linkage, parts: Sequence[Any], positions: np.ndarray) -> np.ndarray:
    """Per pose and part (cos, sin, tx, ty), shape (m, P, 4), from joint positions (m, J, 2)."""

    T = part_transforms(lk, parts, positions)  # (m, P, 3, 4)
    return np.stack([T[..., 0, 0], T[..., 1, 0], T[..., 0, 3], T[..., 1, 3]], axis=-1)


def scene_data(parts: Sequence[Any], part_meshes: Sequence[Any], poses: np.ndarray,
               hot: Sequence[str] = ()) -> dict:
    """The 3D view's data: `bodies` (each mesh once: name, kind, colour, vertex x, y, z in
    mm at x̄ and triangles i, j, k) and `poses` (per pose the flattened (P, 4) transforms).
    With `hot` part names, those are red and every other part faint."""
    bodies = []
    for p, mk in zip(parts, part_meshes):
        V = np.round(mk.vertices, 3)
        F = mk.triangles
        colour = (HOT if p.name in hot else FAINT) if hot else part_colour(p)
        bodies.append({"name": p.name, "kind": p.kind, "colour": hex_colour(colour),
                       "hot": p.name in hot, "layer": int(p.layer),
                       "x": V[:, 0].tolist(), "y": V[:, 1].tolist(), "z": V[:, 2].tolist(),
                       "i": F[:, 0].tolist(), "j": F[:, 1].tolist(), "k": F[:, 2].tolist()})
    P = np.asarray(poses, float)
    flat = np.concatenate([np.round(P[..., :2], 6), np.round(P[..., 2:], 4)], axis=-1)
    return {"bodies": bodies, "poses": [f.ravel().tolist() for f in flat]}


@dataclass(frozen=True)
class Clearance:
    """Least clearance between parts at each pose.

    Attributes:
        pairs: the tested pairs (a, b), in the report's order.
        least, which: over every tested pair: the least clearance (mm) at each pose,
            shape (m,), and the index into `pairs` of the pair that has it.
        free, free_which: the same over the pairs not joined at a pin (relation "free").
    """

    pairs: tuple[tuple[str, str], ...]
    least: np.ndarray
    which: np.ndarray
    free: np.ndarray
    free_which: np.ndarray


def clearance(report: Any, parts: Sequence[Any], part_meshes: Sequence[Any],
              poses: np.ndarray) -> Clearance:
    """The least clearance at each pose (see the module doc).

    Args:
        report: the `InterferenceReport` of these parts.
        parts: the checked parts (with hardware), in the report's part order.
        part_meshes: their meshes (`meshes`).
        poses: per pose and part (cos, sin, tx, ty), shape (m, P, 4) (`transforms`).
    Returns:
        The Clearance at the m poses.
    """
    poses = np.asarray(poses, float)
    m = poses.shape[0]
    index = {p.name: k for k, p in enumerate(parts)}
    pairs = tuple((pr.a, pr.b) for pr in report.pairs)
    least, which = np.full(m, np.inf), np.full(m, -1)
    free, free_which = np.full(m, np.inf), np.full(m, -1)

    def take(k: int, values: np.ndarray, relation: str) -> None:
        better = values < least
        least[better], which[better] = values[better], k
        if relation == "free":
            better = values < free
            free[better], free_which[better] = values[better], k

    moving = []
    rank = sorted(range(len(pairs)), key=lambda k: (report.pairs[k].clearance, *pairs[k]))
    for k in rank:  # ties: the pair `InterferenceReport.tightest` names first
        pr = report.pairs[k]
        if pr.relation == "hole" or pr.method == "static":
            take(k, np.full(m, pr.clearance), pr.relation)
        else:
            moving.append(k)
    plan = [convex_hull(mk.hull[:, :2]) for mk in part_meshes]
    zr = [(float(mk.hull[:, 2].min()), float(mk.hull[:, 2].max())) for mk in part_meshes]
    for k in sorted(moving, key=lambda k: report.pairs[k].bound):
        pr = report.pairs[k]
        if pr.bound >= least.max() and pr.bound >= free.max():
            break  # neither this pair nor any later one is the least at any pose
        a, b = index[pr.a], index[pr.b]
        take(k, prism_gap(plan[a], zr[a], plan[b], zr[b], poses[:, a], poses[:, b]),
             pr.relation)
    return Clearance(pairs, least, which, free, free_which)


def _placed(poly: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Polygon (H, 2) moved by each pose (m, 4): shape (m, H, 2)."""
    c, s, tx, ty = (pose[:, i, None] for i in range(4))
    x, y = poly[None, :, 0], poly[None, :, 1]
    return np.stack([c * x - s * y + tx, s * x + c * y + ty], axis=-1)


def prism_gap(pa: np.ndarray, za: tuple[float, float], pb: np.ndarray,
               zb: tuple[float, float], A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Gap of two convex prisms (plan polygon, z range) at each of m poses, shape (m,)."""
    dz = max(0.0, zb[0] - za[1], za[0] - zb[1])
    out = np.empty(len(A))
    step = max(1, 2_000_000 // max(1, len(pa) * len(pb)))
    for s in range(0, len(A), step):
        d = polygon_distance(_placed(pa, A[s:s + step]), _placed(pb, B[s:s + step]))
        out[s:s + step] = np.sqrt(d * d + dz * dz)
    return out
