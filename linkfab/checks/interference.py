"""Interference stage: the fabricated 3D parts, proven apart over the motion cycle.

Every part's solid is tessellated once into a watertight mesh (a `manifold3d.Manifold`),
then moved rigidly per pose: a component by its frame (`geometry.component_frames`,
a rotation about z and a translation; the layer already gives z), a pin, shaft or spacer
by its joint's translation x_p(i) − x̄_p. Every pair of parts that is not fastened
together is tested at every pose, in three steps:

1. Broad phase, vectorised over pairs × poses: the exact axis-aligned box of every
   part at every pose (from its convex-hull vertices), and for pairs that come within
   `search`, the distance between their bounding cores (a capsule for a bar, a disc
   for a pin, a rectangle for a plate, times the part's z range): lower bounds of the
   part distance, shape (poses, pairs).
2. Certificates that cover many poses at once, both exact bounds for the meshes:
   - a part that turns about a fixed vertical axis relative to the other (a pin in its
     hole, a bar about its pivot) stays inside the revolution envelope of its mesh
     about that axis; if the envelope and the other part are `g` apart, so are the
     parts at every pose, whatever the angle;
   - once the exact gap g_j is known at a pose j, the gap at pose i is at least
     g_j − δ_ij, δ_ij bounding how far any point of the part moves between the two
     relative poses (a rigid displacement is affine, so over the bounding core it is
     largest at a core vertex; the core's disc adds radius·|Δrotation|).
3. Exact phase (manifold3d) on the poses no certificate covers, closest first: the
   intersection volume where the boxes touch, else `min_gap`. It stops when every
   other pose is certified to lie at least `resolution` above the smallest gap found.

So every tested pose of every pair is covered by an exact test or by a certificate
that is exact for the meshes (which lie within the tessellation tolerance of the
solids). The report gives, per pair, the smallest clearance found with its sample, a
certified lower bound over the tested poses, and every collision (pair, sample, volume).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from linkfab.checks.pairs import (  # noqa: F401  (public)
    VOLUME_TOL,
    PairContext,
    check_pair,
    displacement_bound,
    revolution_envelope,
    summarise,
)
from linkfab.checks.report import Collision, InterferenceReport, PairResult  # noqa: F401  (public)
from linkfab.errors import DesignError, LayeringError, LinkfabError
from linkfab.fabrication.meshes import (  # noqa: F401  (re-exported for callers of the check)
    ANGULAR_TOLERANCE,
    LINEAR_TOLERANCE,
    PartMesh,
    bounding_core,
    mesh_part,
)
from linkfab.fabrication.parts import PartSet, make_parts
from linkfab.kinematics.motion import Motion, simulate
from linkfab.layering.assign import Layering, assign_layers, pinned_layering
from linkfab.model.design import Linkage, load
from linkfab.model.geometry import component_frames, polygon_distance

CONTACT = 1e-3  # mm: gaps below this are contacts (collisions without volume)
SEARCH = 1.0  # mm: exact gaps are reported up to this; farther pairs get a lower bound
RESOLUTION = 0.01  # mm: reported minimum clearances are within this of the true minimum


# -- poses -----------------------------------------------------------------------------------


def part_transforms(linkage: Linkage, parts: Sequence[Any], positions: np.ndarray) -> np.ndarray:
    """Rigid transforms of every part at every pose.

    A part with a component moves by that component's frame; a part with only a joint
    (pin, shaft, spacer) by the joint's translation x_p − x̄_p; any other part is fixed.

    Args:
        linkage: the design.
        parts: P objects with `component` and `joint` attributes.
        positions: joint positions, shape (n, J, 2).
    Returns:
        Affine matrices [R | t], shape (n, P, 3, 4): x = R @ x̄ + t in assembly
        coordinates (rotation about z only; z is unchanged).
    """
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    frames = component_frames(linkage, positions)  # (n, C, 2, 3)
    cidx = {c: k for k, c in enumerate(linkage.components)}
    T = np.zeros((n, len(parts), 3, 4))
    T[..., 0, 0] = T[..., 1, 1] = T[..., 2, 2] = 1.0
    for k, p in enumerate(parts):
        comp, joint = getattr(p, "component", None), getattr(p, "joint", None)
        if comp is not None:
            if comp not in cidx:
                raise DesignError(f"{linkage.source}: part '{p.name}' names unknown "
                                  f"component '{comp}'")
            F = frames[:, cidx[comp]]
            T[:, k, :2, :2] = F[:, :, :2]
            T[:, k, :2, 3] = F[:, :, 2]
        elif joint is not None:
            j = linkage.joint_index(joint)
            T[:, k, :2, 3] = positions[:, j] - linkage.initial[j]
    return T


def pose_samples(n: int, poses: int | Sequence[int] | None = None,
                 extra: Iterable[int] = ()) -> np.ndarray:
    """The motion samples to test.

    Args:
        n: number of motion samples.
        poses: None (every sample), a count N (N samples evenly spread over the cycle),
            or explicit sample indices.
        extra: samples always added (e.g. those of least 2D clearance in the layering);
            only added to the default and counted selections.
    Returns:
        Sorted unique sample indices, shape (m,).
    Raises:
        DesignError: a count < 1 or an index outside 0..n-1.
    """
    extra = [int(e) for e in extra if 0 <= int(e) < n]
    if poses is None:
        return np.arange(n)
    if isinstance(poses, (int, np.integer)) and not isinstance(poses, bool):
        if poses < 1:
            raise DesignError(f"poses must be a positive number of samples, got {poses}")
        base = np.unique(np.floor(np.arange(min(int(poses), n)) * n / min(int(poses), n)))
        return np.unique(np.concatenate([base.astype(int), np.array(extra, dtype=int)]))
    idx = np.asarray(list(poses), dtype=float).reshape(-1)
    if idx.size == 0 or np.any(idx != np.round(idx)) or np.any(idx < 0) or np.any(idx >= n):
        raise DesignError(f"pose indices must be integers in 0..{n - 1}, got {list(poses)!r}")
    return np.unique(idx.astype(int))


def _critical_samples(layering: Layering | None) -> list[int]:
    """The sample of least 2D clearance found by the layering (`Layering.min_clearance`)."""
    mc = None if layering is None else layering.min_clearance
    return [] if mc is None else [int(mc.sample)]


# -- the check ---------------------------------------------------------------------------------


MAX_PAIR_POSES = 10_000_000
"""The most pair-poses one check tests (pairs of parts × poses): about 1.3 µs each; a
check beyond it is refused before meshing (README "Limits"): fewer poses (--poses)."""
MAX_PAIRS = 400_000
"""The most pairs of parts one check tests (about 50 µs each, whatever the poses)."""
_BOX_BLOCK = 1 << 20  # pair-poses per block of the vectorised box test


def _check_work(linkage: Linkage, poses: int, pairs: int, at_least: bool = False,
                reserve: int = 0) -> None:
    """Refuse a check of more than MAX_PAIRS pairs or MAX_PAIR_POSES pair-poses, naming
    the poses (`reserve`: poses the check adds to a --poses count)."""
    if pairs > MAX_PAIRS:
        raise DesignError(
            f"{linkage.source}: the interference check of this design would test "
            f"{'at least ' if at_least else ''}{pairs} pairs of parts; at most {MAX_PAIRS} "
            "are allowed (fewer parts, or fewer layers for the pins to cross: each empty "
            "layer a pin crosses adds a spacer)"
        )
    if poses * pairs > MAX_PAIR_POSES:
        most = max(1, MAX_PAIR_POSES // max(pairs, 1) - reserve)
        raise DesignError(
            f"{linkage.source}: {poses} poses are too many for the interference check of "
            f"this design: it tests {'at least ' if at_least else ''}{pairs} pairs of parts "
            f"at every pose ({poses * pairs / 1e6:.1f} million pair-poses, at most "
            f"{MAX_PAIR_POSES / 1e6:g} million are allowed): check at most {most} poses"
            f"{' (fewer still for the pairs of its other parts)' if at_least else ''} "
            "(linkfab check --poses), or lower [motion] samples (a build checks every "
            "sample)"
        )


def _pair_count(linkage: Linkage, parts: Sequence[Any]) -> int:
    """The number of pairs `_pairs` tests, from the parts (no meshes needed)."""
    drives = {(m.joint, m.drives) for m in linkage.motors}
    comps = {c.name: set(c.joints) for c in linkage.components.values()}
    n = 0
    for i, a in enumerate(parts):
        for b in parts[i + 1:]:
            if not (_fastened(a, b, drives, comps) or _fastened(b, a, drives, comps)):
                n += 1
    return n


def check_interference(
    source: Linkage | str | Path | Pipeline,
    poses: int | Sequence[int] | None = None,
    *,
    motion: Motion | None = None,
    layering: Layering | None = None,
    parts: Sequence[Any] | None = None,
    search: float = SEARCH,
    resolution: float = RESOLUTION,
    contact: float = CONTACT,
    angular_tolerance: float = ANGULAR_TOLERANCE,
    tolerance: float = LINEAR_TOLERANCE,
    jobs: int = 1,
) -> InterferenceReport:
    """Check that no two fabricated parts collide at any tested pose of the cycle.

    Args:
        source: a Linkage or a design file, or a pipeline result (`linkfab.Verified`,
            `linkfab.BuildResult`: anything that is a `Pipeline`). For a Linkage, what
            `motion`, `layering` and `parts` do not give is made here: its cycle, its
            layering (if that refuses a design whose layers are pinned, the pinned stack
            is checked as given: `layering.pinned_layering`), its parts and hardware.
        motion, layering: of the Linkage, when already computed.
        poses: None (every motion sample), a number N of samples evenly spread over
            the cycle, or explicit sample indices. The first two always add the
            layering's sample of least 2D clearance.
        parts: a PartSet (its hardware at the pins is checked too), or the parts to
            check instead of the build's (each with name, kind, component, joint, solid).
        search: exact gaps are reported up to this distance, mm.
        resolution: each pair's minimum clearance is found to within this, mm.
        contact: a gap below this is a contact, reported as a collision, mm.
        angular_tolerance, tolerance: tessellation deflections (rad, mm).
        jobs: threads for the exact phase.
    Returns:
        The InterferenceReport (`.ok` is False when something collides).
    Raises:
        LockupError: the cycle locks up (given a Linkage).
        LayeringError: no layering exists and no layer is pinned (given a Linkage).
        DesignError: bad poses or parts. InterferenceError: a part cannot be meshed.
    """
    if not (0 <= contact < search and resolution >= 0 and 0 < angular_tolerance <= 1
            and tolerance > 0 and int(jobs) >= 1):
        raise LinkfabError(
            "check_interference: need 0 <= contact < search, resolution >= 0, "
            "0 < angular_tolerance <= 1, tolerance > 0 and jobs >= 1")
    tp = time.perf_counter()
    linkage, motion, layering, parts, note = _inputs(source, poses, motion, layering, parts)
    t0 = time.perf_counter()
    names = [str(p.name) for p in parts]
    if not parts:
        raise DesignError(f"{linkage.source}: no parts to check")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise DesignError(f"{linkage.source}: two parts are named '{dup}'")
    pos = np.asarray(motion.positions, dtype=float)
    if pos.ndim != 3 or pos.shape[1:] != (len(linkage.joint_names), 2):
        raise DesignError(f"{linkage.source}: the interference check needs an unbatched "
                          f"motion (positions (n, {len(linkage.joint_names)}, 2)), got {pos.shape}")
    critical = _critical_samples(layering)
    samples = pose_samples(pos.shape[0], poses, critical)
    _check_work(linkage, len(samples), _pair_count(linkage, parts), reserve=len(critical))
    pos = pos[samples]
    if not np.all(np.isfinite(pos)):
        bad = int(samples[np.argmin(np.all(np.isfinite(pos), axis=(1, 2)))])
        raise DesignError(f"{linkage.source}: joint positions are undefined at sample {bad}")
    angles = np.degrees(np.asarray(motion.angles, dtype=float)[samples])

    tm = time.perf_counter()
    meshes = [mesh_part(p, angular_tolerance=angular_tolerance, tolerance=tolerance)
              for p in parts]
    mesh_seconds = time.perf_counter() - tm
    T = part_transforms(linkage, parts, pos)  # (m, P, 3, 4)
    pairs, relation, attached = _pairs(linkage, meshes)
    bound = broad_phase(meshes, T, pairs, search)  # (m, K)

    ctx = PairContext(meshes, T, float(search), float(resolution), float(contact))
    work = [(pairs[k], bound[:, k]) for k in range(len(pairs))]
    if jobs > 1 and len(work) > 1:
        with ThreadPoolExecutor(max_workers=int(jobs)) as pool:
            outcomes = list(pool.map(lambda w: check_pair(ctx, *w), work))
    else:
        outcomes = [check_pair(ctx, *w) for w in work]

    pair_results, collisions = [], []
    for (a, b), rel, r in zip(pairs, relation, outcomes):
        pr, cols = summarise(names[a], names[b], rel, r, samples, angles, ctx)
        pair_results.append(pr)
        collisions += cols
    rank = {nm: i for i, nm in enumerate(names)}
    collisions.sort(key=lambda c: (c.sample, rank[c.a], rank[c.b]))
    settings = {"angular_tolerance": angular_tolerance, "tolerance": tolerance,
                "search": search, "resolution": resolution, "contact": contact,
                "volume_tol": VOLUME_TOL, "jobs": int(jobs)}
    return InterferenceReport(
        design=linkage.name,
        source=linkage.source,
        parts=tuple(names),
        samples=samples,
        angles=angles,
        pairs=tuple(pair_results),
        attached=tuple((names[a], names[b]) for a, b in attached),
        collisions=tuple(collisions),
        pair_poses=len(pairs) * len(samples),
        exact_tests=sum(r.tests for r in outcomes),
        seconds=time.perf_counter() - t0,
        mesh_seconds=mesh_seconds,
        prepare_seconds=t0 - tp,
        settings=settings,
        repaired=tuple(m.name for m in meshes if m.repaired),
        note=note,
    )


def broad_phase(meshes: Sequence[PartMesh], T: np.ndarray, pairs: Sequence[tuple[int, int]],
                search: float = SEARCH) -> np.ndarray:
    """Lower bounds of the distance of every pair at every pose, vectorised.

    The distance between the exact boxes of the two parts at that pose; for pairs whose
    boxes come within `search`, also the distance between their cores (`_core_bound`),
    whichever is larger.

    Args:
        meshes: the P parts.
        T: their transforms, shape (m, P, 3, 4) (`part_transforms`).
        pairs: K pairs of part indices.
        search: pairs never within this of each other skip the core bound, mm.
    Returns:
        Lower bounds, mm, shape (m, K) (0 where the boxes touch).
    """
    if not pairs:
        return np.zeros((T.shape[0], 0))
    lo, hi = _world_boxes(meshes, T)  # (m, P, 3) each
    ia, ib = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    box = np.empty((T.shape[0], len(pairs)))  # (m, K)
    rows = max(1, _BOX_BLOCK // len(pairs))
    for a in range(0, T.shape[0], rows):
        la, ha = lo[a:a + rows], hi[a:a + rows]
        gap = np.maximum(0.0, np.maximum(la[:, ib] - ha[:, ia], la[:, ia] - ha[:, ib]))
        box[a:a + rows] = np.sqrt(np.sum(gap * gap, axis=-1))
    near = np.flatnonzero(np.min(box, axis=0) < search)
    if len(near):
        box[:, near] = np.maximum(box[:, near], _core_bound(meshes, T, ia[near], ib[near]))
    return box


@runtime_checkable
class Pipeline(Protocol):
    """What a pipeline result holds: `linkfab.Verified`, `linkfab.BuildResult`."""

    linkage: Linkage
    motion: Motion
    layering: Layering
    parts: PartSet


def _inputs(source: Linkage | str | Path | Pipeline, poses: Any, motion: Motion | None,
            layering: Layering | None, parts: Sequence[Any] | None,
            ) -> tuple[Linkage, Motion, Layering | None, list, str]:
    """(linkage, motion, layering, parts with their hardware, note) of what to check. A
    Linkage whose components alone make too many pair-poses is refused before its
    layering and parts are made."""
    if isinstance(source, (str, Path)):
        source = load(source)
    note = ""
    if isinstance(source, Linkage):
        lk = source
        if parts is None:
            C = len(lk.components)
            _check_work(lk, len(pose_samples(len(lk.motion.phi()), poses)), C * (C - 1) // 2,
                        at_least=True)
        motion = simulate(lk) if motion is None else motion
        if layering is None and parts is None:
            try:
                layering = assign_layers(lk, motion)
            except LayeringError as e:
                if not any(c.layer is not None for c in lk.components.values()):
                    raise
                layering = pinned_layering(lk, motion)
                note = f"the layering refused the pinned layers ({e}); checked the pinned stack"
        if parts is None:
            parts = make_parts(lk, layering)
    elif isinstance(source, Pipeline):
        lk, motion, layering = source.linkage, source.motion, source.layering
        parts = source.parts if parts is None else parts
    else:
        raise LinkfabError("check_interference: expected a Linkage, a design file or a "
                           f"pipeline result (linkfab.Verified, BuildResult), got "
                           f"{type(source).__name__}")
    hardware = list(parts.fasteners()) if isinstance(parts, PartSet) else []
    return lk, motion, layering, list(parts) + hardware, note


def _pairs(linkage: Linkage, meshes: Sequence[PartMesh]):
    """Pairs to test (i < j), their relation, and the attached pairs left out."""
    from linkfab.fabrication.parts import printed_pins

    drives = {(m.joint, m.drives) for m in linkage.motors}
    comps = {c.name: set(c.joints) for c in linkage.components.values()}
    fused = {}  # print-in-place: printed pin -> the part it is fused to (the one at its
    for jt in printed_pins(linkage):  # foot: the lowest, or the top one for a cap below)
        pin = next((m for m in meshes if m.kind == "pin" and m.joint == jt), None)
        cap = next((m for m in meshes if m.kind == "hardware" and m.joint == jt), None)
        at = [] if pin is None else [m for m in meshes if m.kind != "hardware"
                                     and m is not pin and _in_hole(pin, m, comps)]
        if at:
            up = cap is None or cap.hull[:, 2].min() >= pin.hull[:, 2].max() - 1e-6
            fused[jt] = (min(at, key=lambda m: m.hull[:, 2].min()) if up else
                         max(at, key=lambda m: m.hull[:, 2].max())).name
    pairs, relation, attached = [], [], []
    for i, a in enumerate(meshes):
        for j in range(i + 1, len(meshes)):
            b = meshes[j]
            if _fastened(a, b, drives, comps, fused) or _fastened(b, a, drives, comps, fused):
                attached.append((i, j))
                continue
            pairs.append((i, j))
            relation.append("hole" if _in_hole(a, b, comps) or _in_hole(b, a, comps)
                            else "free")
    return pairs, relation, attached


def _fastened(a: PartMesh, b: PartMesh, drives: set, comps: dict,
              fused: dict | None = None) -> bool:
    """A motor shaft and the component it drives (D-shaft in a D-hole: they turn as one);
    the hardware of a pin and the parts at its joint (the washers bear on them). A
    printed pin (`fused`: joint -> part name) is one body with its cap and the part it
    is fused to, and clear of every other part: the parts that turn on it, the top one
    under its cap."""
    if fused and a.joint in fused and a.component is None and a.kind in ("pin", "hardware"):
        return b.name == fused[a.joint] or (b.joint == a.joint and b.component is None
                                            and b.kind in ("pin", "hardware"))
    if a.kind == "hardware" and a.joint is None:  # a frame's mounting screw and tube
        return b.component == a.component
    if a.kind == "hardware":
        return b.joint == a.joint or a.joint in comps.get(b.component, ())
    return a.kind == "shaft" and a.component is None and (a.joint, b.component) in drives


def _in_hole(a: PartMesh, b: PartMesh, comps: dict) -> bool:
    """Part a (pin, shaft, spacer at a joint) passes through a hole of b at that joint
    (b is a component with that joint, or a spacer on it, and their heights overlap)."""
    if a.component is not None or a.joint is None or b.kind == "hardware":
        return False  # (a mounting screw's tube stands under its frame: no hole)
    at_joint = a.joint in comps.get(b.component, ()) if b.component is not None else (
        b.joint == a.joint)
    za, zb = (a.hull[:, 2].min(), a.hull[:, 2].max()), (b.hull[:, 2].min(), b.hull[:, 2].max())
    return at_joint and min(za[1], zb[1]) - max(za[0], zb[0]) > 1e-9


def _core_bound(meshes: Sequence[PartMesh], T: np.ndarray, ia: np.ndarray,
                ib: np.ndarray) -> np.ndarray:
    """Lower bound of the distance of pairs (ia[k], ib[k]) at every pose from their
    cores: each part lies in (core ⊕ disc(radius)) × [z_min, z_max], so the parts are at
    least sqrt(d_xy² + d_z²) apart. Shape (m, K)."""

    core = np.stack([mk.core for mk in meshes])  # (P, 4, 2)
    rad = np.array([mk.radius for mk in meshes])
    zlo = np.array([mk.hull[:, 2].min() for mk in meshes])
    zhi = np.array([mk.hull[:, 2].max() for mk in meshes])
    X = np.einsum("npij,pkj->npki", T[:, :, :2, :2], core) + T[:, :, None, :2, 3]  # (m,P,4,2)
    out = np.empty((T.shape[0], len(ia)))
    step = max(1, 20000 // max(1, T.shape[0]))
    for s in range(0, len(ia), step):
        a, b = ia[s:s + step], ib[s:s + step]
        d = polygon_distance(X[:, a], X[:, b]) - rad[a] - rad[b]
        dz = np.maximum(0.0, np.maximum(zlo[b] - zhi[a], zlo[a] - zhi[b]))
        out[:, s:s + step] = np.sqrt(np.maximum(d, 0.0) ** 2 + dz**2)
    return out


def _world_boxes(meshes: Sequence[PartMesh], T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned boxes of every part at every pose, (lo, hi), each (m, P, 3)
    (the transforms turn about z only, so the plane hull and the z range suffice)."""
    m, P = T.shape[:2]
    lo, hi = np.empty((m, P, 3)), np.empty((m, P, 3))
    for k, mesh in enumerate(meshes):
        c, s = T[:, k, 0, 0, None], T[:, k, 1, 0, None]
        x, y = mesh.hull[:, 0], mesh.hull[:, 1]
        X = c * x - s * y  # (m, H)
        Y = s * x + c * y
        lo[:, k, 0], hi[:, k, 0] = X.min(1) + T[:, k, 0, 3], X.max(1) + T[:, k, 0, 3]
        lo[:, k, 1], hi[:, k, 1] = Y.min(1) + T[:, k, 1, 3], Y.max(1) + T[:, k, 1, 3]
        lo[:, k, 2] = mesh.hull[:, 2].min() + T[:, k, 2, 3]
        hi[:, k, 2] = mesh.hull[:, 2].max() + T[:, k, 2, 3]
    return lo, hi


