"""Layers stage: a collision-free stack of flat parts over the whole motion cycle, with
the fewest layers.

The swept-clearance check, its parts, footprints and rules: `layering.clearance`.

Assignment: whether any stack exists is decided first by an integer program over the
order of the parts (scipy's HiGHS `milp`; splitting a layer, or spreading layers apart,
keeps every rule, so a stack exists iff an order does); if none does, `LayeringError` names an irreducible set of
rules that cannot all hold (a deletion filter). Then an exact search with pruning
(domain propagation, clique bounds, mirror symmetry, branch and bound on the span)
finds the fewest layers, then the least total pin span (sum over pins of highest −
lowest layer), with the layers pinned in the design respected. If it needs more than
`SEARCH_NODES` search nodes (a work budget, not a time: a design gets the same stack on
any machine, however busy), a greedy insertion heuristic (best of several orders) gives
the stack instead; `Layering.optimal` and `Layering.span_optimal` say what was proven.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from linkfab.errors import DesignError, LayeringError
from linkfab.kinematics.cycle import check_between
from linkfab.kinematics.motion import Motion, simulate
from linkfab.layering.clearance import (  # noqa: F401  (Sweep, pin_keepout, sweep: public here)
    Sweep,
    columns,
    least_clearance,
    pin_keepout,
    sweep,
)
from linkfab.layering.result import Conflict, Layering
from linkfab.layering.solve import (
    Problem,
    Solution,
    solve,
    total_span,
    turn_bolts,
)
from linkfab.model import geometry as geo
from linkfab.model.design import Linkage

# -- the stage -------------------------------------------------------------------------


def assign_layers(linkage: Linkage, motion: Motion | None = None) -> Layering:
    """Assign every component to a layer so that nothing collides over the whole cycle.

    Args:
        linkage: the design (layers pinned with `layer = N` are respected).
        motion: a motion of `linkage`, unbatched (positions (n, J, 2)); default
            `simulate(linkage, strict=True)` at the design's samples.
    Returns:
        The Layering: fewest layers, then least total pin span.
    Raises:
        LockupError: the cycle locks up (at a sample, or between two samples).
        LayeringError: no stack exists (under the pinned layers); the message names the
            parts (or the pin and the part) and the sample where they meet; the
            attributes `conflicts` (tuple of Conflict, pin conflicts with the pin's joint
            as `a`) and `pinned` (component -> layer) hold the same culprits: a set of
            rules that cannot all hold together.
        DesignError: `motion` is batched, incomplete, or not a motion of `linkage`.
    """
    phi, pos, closing = _motion_arrays(linkage, motion)
    sw = sweep(linkage, phi, pos, closing)
    prob = problem(linkage, sw)
    try:
        sol = solve(prob)
    except LayeringError as e:  # name the design file, keep the structured culprits
        raise e.named(linkage.source) from None
    turned, sol, directions = turn_bolts(prob, sol)
    heads_down = frozenset(p for p, a, b in zip(prob.pins, prob.margin, turned.margin) if a != b)
    return _layering(linkage, pos, phi, sw, turned, sol, heads_down, directions)


def _motion_arrays(lk: Linkage, motion: Motion | None) -> tuple[np.ndarray, np.ndarray,
                                                                 float | None]:
    if motion is None:
        motion = simulate(lk, strict=True)
    pos = np.asarray(motion.positions, float)
    phi = np.asarray(motion.angles, float)
    if pos.ndim != 3 or pos.shape[1:] != (len(lk.joint_names), 2) or phi.shape != pos.shape[:1]:
        raise DesignError(
            f"{lk.source}: assign_layers needs an unbatched motion of this linkage "
            f"(positions (n, {len(lk.joint_names)}, 2)), got {pos.shape}"
        )
    if not motion.complete or not np.all(np.isfinite(pos)):
        bad = int(np.argmin(np.asarray(motion.valid)))
        raise DesignError(f"{lk.source}: the motion is incomplete (locks up at sample {bad})")
    check = simulate(lk, angles=phi[:1], strict=True).positions[0]
    scale = 1.0 + float(np.abs(pos).max())
    if not np.allclose(check, pos[0], rtol=0, atol=1e-6 * scale):
        raise DesignError(f"{lk.source}: the motion given is not a motion of this linkage")
    check_between(lk, motion)  # the sweep covers the continuous motion: it must exist
    return phi, pos, motion.closing


# -- the combinatorial problem (built from the sweep; solved in layers_solve) ------------

def problem(lk: Linkage, sw: Sweep) -> Problem:
    comps = tuple(lk.components)
    C = sw.ncomp
    edges, why = [], []
    for i, j, joint in sw.joint_pairs:
        edges.append((i, j))
        r = geo.footprint_radius(lk)
        why.append(Conflict(comps[i], comps[j], "joint", 0, 0.0, -2 * r, joint))
    blocks, bwhy, pairs, pwhy = [], [], [], []
    for q, c in enumerate(sw.conflict):
        if c is None:
            continue
        a, b = int(sw.qa[q]), int(sw.qb[q])
        conf = Conflict(sw.names[a], sw.names[b], c[0], c[1], c[2], c[3], pin=a >= C)
        if a < C:
            edges.append((a, b))
            why.append(conf)
        elif b < C:
            blocks.append((a - C, b))
            bwhy.append(conf)
        else:
            pairs.append((a - C, b - C))
            pwhy.append(conf)
    order = sorted(range(len(edges)), key=lambda e: edges[e])
    edges = [edges[e] for e in order]
    why = [why[e] for e in order]
    cols = columns(lk)
    shafts = {m.joint for m in lk.motors}
    pins = tuple(c.name for c in cols)
    members = tuple(np.array([comps.index(m) for m in c.members]) for c in cols)
    pinned = {i: c.layer for i, c in enumerate(lk.components.values()) if c.layer is not None}
    return Problem(
        comps,
        np.array(edges, int).reshape(-1, 2),
        tuple(why),
        pins,
        members,
        np.array(blocks, int).reshape(-1, 2),
        tuple(bwhy),
        MappingProxyType(pinned),
        tuple(c.keep for c in cols),
        np.array(pairs, int).reshape(-1, 2),
        tuple(pwhy),
        frozenset(i for i, c in enumerate(cols) if c.tool),
        frozenset(i for i, c in enumerate(cols)  # printed pins keep their caps on top
                  if not c.tool and c.name not in shafts and lk.fastener(c.name).kind == "printed"),
    )


def _layering(lk, pos, phi, sw: Sweep, prob: Problem, sol: Solution,
              heads_down: frozenset = frozenset(), directions: bool = True) -> Layering:
    l = sol.layer
    C = sw.ncomp
    count = int(l.max()) + 1
    pins = {p: (int(l[m].min()), int(l[m].max())) for p, m in zip(prob.pins, prob.members)}
    fab = lk.fabrication
    z = tuple(
        (k * (fab.thickness + fab.layer_gap), k * (fab.thickness + fab.layer_gap) + fab.thickness)
        for k in range(count)
    )
    # parts sharing a layer: same-layer component pairs, and pins through a component's layer
    same = np.zeros(len(sw.qa), bool)
    cc = sw.qa < C
    same[cc] = l[sw.qa[cc]] == l[sw.qb[cc]]
    # a pin's hardware reaches `margin` layers beyond its span
    e = np.array(prob.margin, int).reshape(-1, 2)
    reach_lo = np.array([pins[p][0] for p in prob.pins], int).reshape(-1) - e[:, 0]
    reach_hi = np.array([pins[p][1] for p in prob.pins], int).reshape(-1) + e[:, 1]
    pp = ~cc & (sw.qb < C)
    if pp.any():
        lv = l[sw.qb[pp]]
        same[pp] = (lv >= reach_lo[sw.qa[pp] - C]) & (lv <= reach_hi[sw.qa[pp] - C])
    p2 = ~cc & (sw.qb >= C)
    if p2.any():  # pin pairs whose reaches share a layer
        a, b = sw.qa[p2] - C, sw.qb[p2] - C
        same[p2] = (np.maximum(reach_lo[a], reach_lo[b]) <= np.minimum(reach_hi[a], reach_hi[b]))
    real = set(lk.pins)  # (the tools' columns are not pins)
    min_clear, cbound = None, None
    qs = np.nonzero(same)[0]
    if len(qs):
        min_clear, cbound = least_clearance(pos, phi, sw, qs)
    edges_c = tuple(prob.edge_why)
    blocks_c = tuple(sorted(prob.block_why, key=lambda w: (w.a, prob.comps.index(w.b))))
    return Layering(
        layer=MappingProxyType({c: int(l[i]) for i, c in enumerate(prob.comps)}),
        count=count,
        pins=MappingProxyType({p: v for p, v in pins.items() if p in real}),
        keepout=MappingProxyType({p: m for p, m in zip(prob.pins, prob.margin) if p in real}),
        heads_down=heads_down,
        directions_optimal=directions,
        conflicts=edges_c,
        pin_conflicts=blocks_c,
        pin_pairs=tuple(prob.pair_why),
        optimal=sol.optimal,
        span=total_span(prob, l),
        span_optimal=sol.span_optimal,
        method=sol.method,
        z=z,
        min_clearance=min_clear,
        clearance_bound=cbound,
        samples=len(phi),
        closed=sw.closed,
        refined=sw.refined,
        **_names(lk),
    )


def layering_of(lk: Linkage, pos: np.ndarray, phi: np.ndarray, sw: Sweep, prob: Problem,
                sol: Solution, heads_down: frozenset = frozenset(),
                directions: bool = True) -> Layering:
    """The Layering of a solved `problem(lk, sweep(...))`, for callers that add rules to
    the Problem (pipeline/machine.py: frames at both ends, flush throw pins)."""
    return _layering(lk, pos, phi, sw, prob, sol, heads_down, directions)


def pin_spans(lk: Linkage, layer: Mapping[str, int]) -> dict[str, tuple[int, int]]:
    """pin -> (lowest, highest) layer of the components it joins, for a stack `layer`
    (component -> layer)."""
    out = {}
    for j in lk.pins:
        ls = [layer[c] for c in lk.components_of(j)]
        out[j] = (min(ls), max(ls))
    return out


def pinned_layering(linkage: Linkage, motion: Motion) -> Layering:
    """The stack a design pins, taken as given (for checking a pinned stack that the
    layering refuses): pinned components keep their layer, the others get one new layer
    each above the highest pinned one, in file order; nothing of it is proven."""
    comps = linkage.components.values()
    top = max((c.layer for c in comps if c.layer is not None), default=-1)
    layer, k = {}, top + 1
    for c in comps:
        if c.layer is not None:
            layer[c.name] = c.layer
        else:
            layer[c.name], k = k, k + 1
    count = max(layer.values()) + 1
    spans = pin_spans(linkage, layer)
    keep = pin_keepout(linkage)
    fab = linkage.fabrication
    pitch = fab.thickness + fab.layer_gap
    return Layering(
        layer=MappingProxyType(layer),
        count=count,
        pins=MappingProxyType(spans),
        keepout=MappingProxyType({j: keep[j][1] for j in spans}),
        heads_down=frozenset(),
        directions_optimal=False,
        conflicts=(),
        pin_conflicts=(),
        pin_pairs=(),
        optimal=False,
        span=sum(b - a for a, b in spans.values()),
        span_optimal=False,
        method="pinned",
        z=tuple((i * pitch, i * pitch + fab.thickness) for i in range(count)),
        min_clearance=None,
        clearance_bound=None,
        samples=int(np.asarray(motion.positions).shape[-3]),
        closed=motion.closing is not None,
        refined=0,
        **_names(linkage),
    )


def _names(lk: Linkage) -> dict:
    """The Layering fields that name the design and what each pin joins."""
    return {"design": lk.name, "source": lk.source,
            "joins": MappingProxyType({j: tuple(lk.components_of(j)) for j in lk.pins})}
