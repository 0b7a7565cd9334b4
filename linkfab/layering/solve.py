"""The combinatorial half of the layers stage: given which pairs of parts may not share
a layer and which parts must stay outside which pin's span (a `Problem`, built from the
sweep in `layers`), find the fewest layers, then the least total pin span, exactly
(integer program for feasibility, then a search with pruning), or by a stated heuristic
after `SEARCH_NODES`; refusals name an irreducible set of rules (see `layers`)."""

from __future__ import annotations

import math
from dataclasses import replace
from itertools import product

import numpy as np

from linkfab.errors import LayeringError
from linkfab.layering.problem import (  # noqa: F401  (TOOL_REACH, lower_bound: public here)
    TOOL_REACH,
    Problem,
    Solution,
    lower_bound,
    max_layers,
    restricted,
    total_span,
    violations,
)
from linkfab.layering.search import SPAN_NODES, Budget, Search, compact, exact_search

# Work budgets of the exact search, in search nodes (about 0.13 ms each here), not seconds:
# the same design gives the same stack on any machine, however busy.
SEARCH_NODES = 100_000  # for the layer count, before the greedy heuristic is used instead
TURN_PINS = 9  # bolt directions are all tried up to this many pins (2^n stacks)
TURN_NODES = 25_000  # for trying bolt directions
MILP_TIME = 10.0  # seconds for one integer program (order feasibility)



def solve(prob: Problem) -> Solution:
    """Feasibility first (pinned layers alone, then the order of the parts), then the
    fewest layers and least pin span, exactly unless the search runs out of its node budget."""
    _check_pinned(prob)
    feasible, order = _order_milp(prob)
    if not feasible:
        _explain(prob, pinned=False)
    res = exact_search(prob, order, Budget(SEARCH_NODES))
    if res is None:
        _explain(prob, pinned=True)
    return res


def turn_bolts(prob: Problem, sol: Solution) -> tuple[Problem, Solution, bool]:
    """Bolt directions: a bolt may also go in head down (nut up), which swaps the layers
    its hardware reaches below and above. Tries the directions of the pins whose two
    sides differ, fewest turned first (without pinned layers the first such pin stays:
    turning every bolt over mirrors the stack), for fewer layers than `sol`; then the
    least span for the best. Returns the problem with the directions chosen, its
    solution, and whether every direction was proven no better (all tried, each search
    complete). Pins in `upright` (printed pins: a cap under the stack would print on
    supports) keep their direction."""
    asym = [p for p, (b, a) in enumerate(prob.margin)
            if b != a and p not in prob.up and p not in prob.upright]
    # with nothing pinned and every bolt free, turning all over mirrors the stack
    turnable = asym if prob.pinned or prob.upright else asym[1:]
    if not turnable:
        return prob, sol, True
    if len(turnable) > TURN_PINS:
        return prob, sol, False
    budget = Budget(TURN_NODES)
    best_p, best_l, K = prob, sol.layer, int(sol.layer.max()) + 1
    proven = sol.optimal
    combos = sorted((f for f in product((False, True), repeat=len(turnable)) if any(f)), key=sum)
    for flips in combos:
        margin = list(prob.margin)
        for p, f in zip(turnable, flips):
            if f:
                margin[p] = margin[p][::-1]
        trial = replace(prob, margin=tuple(margin))
        while K > 1:  # fewer layers with these directions?
            if budget.spent:
                return _finish_turn(prob, sol, best_p, best_l, False)
            found, complete = Search(trial, K - 1, budget).solve(False)
            proven &= complete
            if found is None:
                break
            best_p, best_l, K = trial, found, K - 1
    return _finish_turn(prob, sol, best_p, best_l, proven)


def _finish_turn(prob, sol, best_p, best_l, proven) -> tuple[Problem, Solution, bool]:
    if best_p is prob:
        return prob, sol, proven
    K = int(best_l.max()) + 1
    span_sol, complete = Search(best_p, K, Budget(SPAN_NODES)).solve(
        True, hint=best_l, bound=total_span(best_p, best_l))
    layer = compact(best_p, span_sol if span_sol is not None else best_l)
    return best_p, Solution(layer, sol.optimal and proven, complete, sol.method), proven


def _check_pinned(prob: Problem) -> None:
    """Contradictions among pinned components alone, explained by name."""
    l = np.full(len(prob.comps), -1)
    for c, k in prob.pinned.items():
        l[c] = k
    bad_e, bad_b, bad_p = violations(prob, l)
    if bad_e:
        _raise(prob, bad_e[:1], [], [], together=False)
    if bad_b:
        _raise(prob, [], bad_b[:1], [], together=False)
    if bad_p:
        _raise(prob, [], [], [], together=False, bad_p=bad_p[:1])


def _raise(
    prob: Problem, bad_e: list[int], bad_b: list[int], pins: list[int], together: bool = True,
    bad_p: list[int] = (),
) -> None:
    """LayeringError naming the parts of the given edges, blocks and pinned components.
    `together`: they cannot all hold at once (an irreducible set); otherwise each one is
    broken by the pinned layers alone."""
    lines = [f"'{prob.comps[c]}' is pinned to layer {prob.pinned[c]}" for c in pins]
    for e in bad_e:
        w = prob.edge_why[e]
        la = prob.pinned.get(prob.comps.index(w.a))
        lb = prob.pinned.get(prob.comps.index(w.b))
        if w.kind == "joint":
            text = f"'{w.a}' and '{w.b}' share joint '{w.joint}'"
        else:
            text = (
                f"'{w.a}' and '{w.b}' meet at sample {w.sample} "
                f"(motor angle {math.degrees(w.angle):.3f}°, clearance {w.clearance:.3f} mm)"
            )
        if not together and la is not None and la == lb:
            text += f" but are both pinned to layer {la}"
        lines.append(text)
    for b in bad_b:
        w = prob.block_why[b]
        p, d = prob.blocks[b]
        joined = ", ".join(f"'{prob.comps[c]}'" for c in prob.members[p])
        text = (
            f"pin '{w.a}' (joining {joined}) and '{w.b}' meet at sample {w.sample} "
            f"(motor angle {math.degrees(w.angle):.3f}°, clearance {w.clearance:.3f} mm)"
        )
        if not together:
            span = sorted({prob.pinned[c] for c in prob.members[p] if c in prob.pinned})
            text += (
                f", but the pinned layers put '{w.b}' (layer {prob.pinned[int(d)]}) inside "
                f"the pin's span (layers {span[0]}..{span[-1]})"
            )
        lines.append(text)
    for k in bad_p:
        w = prob.pair_why[k]
        text = (
            f"the hardware of pins '{w.a}' and '{w.b}' meets at sample {w.sample} "
            f"(motor angle {math.degrees(w.angle):.3f}°, clearance {w.clearance:.3f} mm)"
        )
        if not together:
            text += ", but the pinned layers put their stacks next to each other"
        lines.append(text)
    if not together:
        head = "the pinned layers make the stack impossible"
    elif pins:
        head = "the pinned layers make the stack impossible; these rules cannot all hold"
    else:
        head = "no collision-free stack of layers exists; these rules cannot all hold"
    conflicts = tuple(prob.edge_why[e] for e in bad_e) + tuple(
        prob.block_why[b] for b in bad_b
    ) + tuple(prob.pair_why[k] for k in bad_p)
    if not together:  # the pinned components involved
        pins = [prob.comps.index(w.a) for w in (prob.edge_why[e] for e in bad_e)]
        pins += [prob.comps.index(w.b) for w in (prob.edge_why[e] for e in bad_e)]
        for b in bad_b:
            pins += [int(prob.blocks[b][1])] + prob.members[prob.blocks[b][0]].tolist()
        for k in bad_p:
            pins += [c for q in prob.pairs[k].tolist() for c in prob.members[q].tolist()]
        pins = sorted({c for c in pins if c in prob.pinned})
    raise LayeringError(f"{head}: " + "; ".join(lines), conflicts=conflicts,
                        pinned={prob.comps[c]: prob.pinned[c] for c in pins})


def _order_milp(
    prob: Problem, blocks: list[int] | None = None, pairs: list[int] | None = None
) -> tuple[bool, np.ndarray | None]:
    """A stack with every component on its own layer, ignoring pinned layers, or None.

    A stack exists (without pinned layers) iff some total order of the components puts
    each blocked component on one side of all the members of the pin, and the members of
    the two pins of a pin pair on either side of each other (splitting a layer into
    consecutive layers, and spreading layers apart, keeps every rule), so this decides
    feasibility. Variables
    o[a, b] (a below b) with transitivity; a block makes o[d, c] equal for all members c.
    Returns (False, None) if no order exists, else (True, layers): the layer of each
    component (a permutation), shape (C,), or None if MILP_TIME ran out undecided."""
    from itertools import combinations

    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import coo_array

    n_all = len(prob.comps)
    blocks = range(len(prob.blocks)) if blocks is None else blocks
    pairs = range(len(prob.pairs)) if pairs is None else pairs
    # Only the components a block or a pin pair names are ordered: the others have no
    # rule of the order and go on top, in file order (a long linkage has many of them,
    # and the transitivity rows grow with the cube of the components ordered).
    used: set[int] = set()
    for bi in blocks:
        p, d = prob.blocks[bi]
        used |= {int(d), *prob.members[p].tolist()}
    for k in pairs:
        p, q = prob.pairs[k].tolist()
        used |= {*prob.members[p].tolist(), *prob.members[q].tolist()}
    keep = sorted(used)
    rest = [c for c in range(n_all) if c not in used]
    local = {c: i for i, c in enumerate(keep)}
    C = len(keep)
    if C <= 1:
        return True, np.array(np.argsort(keep + rest), int)
    col = {}
    for a, b in combinations(range(C), 2):
        col[a, b] = len(col)
    rows, cols, vals, rlo, rhi = [], [], [], [], []
    r = 0
    for i, j, k in combinations(range(C), 3):
        rows += [r, r, r]
        cols += [col[i, j], col[j, k], col[i, k]]
        vals += [1.0, 1.0, -1.0]
        rlo.append(0.0)
        rhi.append(1.0)
        r += 1

    def o(a, b):  # o(a below b) = coef * x[col] + const
        return (col[a, b], 1.0, 0.0) if a < b else (col[b, a], -1.0, 1.0)

    def same_side(ab: list[tuple[int, int]]) -> None:  # o(a, b) equal for every pair
        nonlocal r
        c0, a0, k0 = o(*ab[0])
        for a, b in ab[1:]:
            c1, a1, k1 = o(a, b)
            rows.extend((r, r))
            cols.extend((c1, c0))
            vals.extend((a1, -a0))
            rlo.append(k0 - k1)
            rhi.append(k0 - k1)
            r += 1

    def below(ab: list[tuple[int, int]]) -> None:  # o(a, b) = 1 for every pair
        nonlocal r
        for a, b in ab:
            c1, a1, k1 = o(a, b)
            rows.append(r)
            cols.append(c1)
            vals.append(a1)
            rlo.append(1.0 - k1)
            rhi.append(1.0 - k1)
            r += 1

    for bi in blocks:
        p, d = prob.blocks[bi]
        ab = [(local[c], local[int(d)]) for c in prob.members[p].tolist()]
        below(ab) if p in prob.up else same_side(ab)
    for k in pairs:
        p, q = prob.pairs[k].tolist()
        A_ = [local[c] for c in prob.members[p].tolist()]
        B_ = [local[c] for c in prob.members[q].tolist()]
        if set(A_) & set(B_) or (p in prob.up and q in prob.up):  # never apart
            return False, None
        if q in prob.up:
            p, A_, B_ = q, B_, A_
        ab = [(a, b) for a in A_ for b in B_]
        below(ab) if p in prob.up else same_side(ab)
    nv = len(col)
    A = coo_array((np.asarray(vals, float), (np.asarray(rows, np.int32),
                                              np.asarray(cols, np.int32))), shape=(r, nv)).tocsr()
    A.indices, A.indptr = A.indices.astype(np.int32), A.indptr.astype(np.int32)  # scipy < 1.15
    res = milp(
        np.zeros(nv),
        integrality=np.ones(nv),
        bounds=Bounds(0, 1),
        constraints=LinearConstraint(A, np.array(rlo), np.array(rhi)),
        options={"time_limit": MILP_TIME, "disp": False},
    )
    if res.x is None:
        return res.status != 2, None  # 2: proven infeasible; else out of time
    x = np.round(res.x)
    above = np.zeros(C, int)  # number of ordered components above each one
    for (a, b), j in col.items():
        if x[j] > 0.5:
            above[a] += 1
        else:
            above[b] += 1
    layer = np.empty(n_all, int)
    layer[keep] = (C - 1) - above
    layer[rest] = C + np.arange(len(rest))
    return True, layer


def _deletion_filter(items: list, feasible) -> list:
    """An irreducible infeasible subset of `items` (removing any one makes the rest
    feasible), by deletion with shrinking chunks; `feasible(subset) -> bool`."""
    core = list(items)
    chunk = max(1, len(core) // 2)
    while True:
        i = 0
        while i < len(core):
            trial = core[:i] + core[i + chunk :]
            if not feasible(trial):
                core = trial
            else:
                i += chunk
        if chunk == 1:
            return core
        chunk = max(1, chunk // 2)


def _explain(prob: Problem, pinned: bool) -> None:
    """Raise LayeringError naming an irreducible set of rules that cannot all hold: pin
    blocks and pin pairs only (no order of the parts works), or with pinned layers and
    conflicts."""
    if not pinned:
        items = [("b", i) for i in range(len(prob.blocks))] + [
            ("q", i) for i in range(len(prob.pairs))]
        core = _deletion_filter(items, lambda its: _order_milp(
            prob, [i for t, i in its if t == "b"], [i for t, i in its if t == "q"])[0])
        _raise(prob, [], sorted(i for t, i in core if t == "b"), [],
               bad_p=sorted(i for t, i in core if t == "q"))
    items = (
        [("p", c) for c in sorted(prob.pinned)]
        + [("b", i) for i in range(len(prob.blocks))]
        + [("q", i) for i in range(len(prob.pairs))]
        + [("e", i) for i in range(len(prob.edges))]
    )

    def feasible(its) -> bool:
        sub = restricted(
            prob,
            [i for t, i in its if t == "e"],
            [i for t, i in its if t == "b"],
            [i for t, i in its if t == "p"],
            [i for t, i in its if t == "q"],
        )
        sol, complete = Search(sub, max_layers(sub), Budget(SEARCH_NODES)).solve(False)
        return sol is not None or not complete

    core = _deletion_filter(items, feasible)
    _raise(
        prob,
        sorted(i for t, i in core if t == "e"),
        sorted(i for t, i in core if t == "b"),
        sorted(i for t, i in core if t == "p"),
        bad_p=sorted(i for t, i in core if t == "q"),
    )


# -- report -------------------------------------------------------------------------------------
