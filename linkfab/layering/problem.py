"""The layers stage's combinatorial problem: components, the pairs that may not share
a layer, the pins whose spans must stay clear, and the rules a stack obeys (`violations`),
with the counting bounds the solvers share (`lower_bound`, `max_layers`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

# -- the combinatorial problem ---------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Problem:
    """The combinatorial problem: components, which pairs may not share a layer (edges),
    which components must stay outside which pin's span (blocks), pinned layers, and how
    many layers beyond its span each pin's hardware reaches (`margin`: (below, above) per
    pin, empty for none): a component blocked by pin p keeps out of
    [lowest − below, highest + above]. Pin pairs (`pairs`) whose hardware (or bare pins)
    meet: their reaches [lowest − below, highest + above] must not share a layer. A tool
(`up`: a pen at a trace point) is a pin whose path runs down from its part through every
layer below: its margin below reaches the bottom of any stack (`TOOL_REACH`), so what it
meets lies above its part, in the order too."""

    comps: tuple[str, ...]
    edges: np.ndarray  # (E, 2) component pairs that may not share a layer
    edge_why: tuple  # per edge: Conflict
    pins: tuple[str, ...]
    members: tuple[np.ndarray, ...]  # per pin: component indices joined by it
    blocks: np.ndarray  # (B, 2): (pin index, component index) outside the pin's span
    block_why: tuple  # per block: Conflict
    pinned: Mapping[int, int]
    margin: tuple[tuple[int, int], ...] = ()  # per pin: (below, above)
    pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))  # (PP, 2) pins
    pair_why: tuple = ()  # per pin pair: Conflict
    up: frozenset[int] = frozenset()  # tools: what their path meets lies above their part
    upright: frozenset[int] = frozenset()  # pins never turned over (printed: cap on top)


def pin_margin(prob: Problem, p: int) -> tuple[int, int]:
    return prob.margin[p] if prob.margin else (0, 0)


def pair_gaps(prob: Problem, p: int, q: int) -> tuple[int, int]:
    """(g_pq, g_qp): pin p's stack below q's needs lowest(q) − highest(p) > g_pq (p's head
    and q's nut), and the other way round lowest(p) − highest(q) > g_qp."""
    (bp, ap), (bq, aq) = pin_margin(prob, p), pin_margin(prob, q)
    return ap + bq, aq + bp


def pair_ok(la: np.ndarray, lb: np.ndarray, g_ab: int, g_ba: int) -> bool:
    """Whether placed layers la (pin a's members) and lb (pin b's) keep the stacks apart."""
    return lb.min() - la.max() > g_ab or la.min() - lb.max() > g_ba


TOOL_REACH = 500  # layers a tool's path reaches below its part: the bottom of any stack


def spread(prob: Problem) -> int:
    """Layers apart that keep every rule in any order that puts what a tool meets above
    it (below + above reaches of the pins; a tool's path needs only the order)."""
    ms = [m for p, m in enumerate(prob.margin) if p not in prob.up]
    return 1 + max((m[0] for m in ms), default=0) + max((m[1] for m in ms), default=0)




@dataclass(frozen=True)
class Solution:
    layer: np.ndarray  # (C,)
    optimal: bool
    span_optimal: bool
    method: str


def total_span(prob: Problem, l: np.ndarray) -> int:
    return int(sum(l[m].max() - l[m].min() for m in prob.members))


def violations(prob: Problem, l: np.ndarray) -> tuple[list[int], list[int], list[int]]:
    """Edges, blocks and pin pairs violated by a complete or partial assignment
    (-1 = unplaced)."""
    la, lb = l[prob.edges[:, 0]], l[prob.edges[:, 1]]
    bad_e = np.nonzero((la >= 0) & (la == lb))[0].tolist()
    bad_b = []
    for n, (p, d) in enumerate(prob.blocks):
        if l[d] < 0:
            continue
        lm = l[prob.members[p]]
        lm = lm[lm >= 0]
        eb, ea = pin_margin(prob, p)
        if len(lm) and lm.min() - eb <= l[d] <= lm.max() + ea:
            bad_b.append(n)
    bad_p = []
    for n, (p, q) in enumerate(prob.pairs.tolist()):
        la, lb = l[prob.members[p]], l[prob.members[q]]
        la, lb = la[la >= 0], lb[lb >= 0]
        if len(la) and len(lb) and not pair_ok(la, lb, *pair_gaps(prob, p, q)):
            bad_p.append(n)
    return bad_e, bad_b, bad_p


def restricted(
    prob: Problem, edges: list[int], blocks: list[int], pinned: list[int] | None = None,
    pairs: list[int] | None = None,
) -> Problem:
    """The problem with only the given edges, blocks, pinned components and pin pairs
    (all pin pairs when None)."""
    pairs = list(range(len(prob.pairs))) if pairs is None else pairs
    return Problem(
        prob.comps,
        prob.edges[edges].reshape(-1, 2),
        tuple(prob.edge_why[e] for e in edges),
        prob.pins,
        prob.members,
        prob.blocks[blocks].reshape(-1, 2),
        tuple(prob.block_why[b] for b in blocks),
        prob.pinned
        if pinned is None
        else MappingProxyType({c: prob.pinned[c] for c in pinned}),
        prob.margin,
        prob.pairs[pairs].reshape(-1, 2),
        tuple(prob.pair_why[k] for k in pairs),
        prob.up,
    )


def max_layers(prob: Problem) -> int:
    """Layers that always suffice if any stack exists: a stack with every component on its
    own layer, `spread` layers apart, above the highest pinned one (spreading layers
    apart keeps every rule)."""
    top = max(prob.pinned.values()) + 1 if prob.pinned else 0
    return max(1, top + (len(prob.comps) - len(prob.pinned)) * spread(prob))

def lower_bound(prob: Problem) -> int:
    cl = cliques(prob)
    lb = max((len(c) for c in cl), default=1)
    if prob.pinned:
        lb = max(lb, max(prob.pinned.values()) + 1)
    return max(lb, 1)


def cliques(prob: Problem) -> list[list[int]]:
    """Greedy maximal cliques of the conflict graph that cover every edge."""
    C = len(prob.comps)
    adj = [set() for _ in range(C)]
    for a, b in prob.edges.tolist():
        adj[a].add(b)
        adj[b].add(a)
    covered: set[tuple[int, int]] = set()
    out = []
    for a, b in sorted(prob.edges.tolist(), key=lambda e: -(len(adj[e[0]]) + len(adj[e[1]]))):
        if (a, b) in covered:
            continue
        cl = [a, b]
        cand = adj[a] & adj[b]
        while cand:
            v = max(sorted(cand), key=lambda x: len(adj[x] & cand))
            cl.append(v)
            cand &= adj[v]
        cl.sort()
        for i in cl:
            for j in cl:
                if i < j:
                    covered.add((i, j))
        out.append(cl)
    return out


