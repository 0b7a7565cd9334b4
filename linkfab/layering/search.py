"""The layers stage's searches: a greedy heuristic over several orders, and the exact
search with pruning that proves the fewest layers, then the least pin span, within a
budget of search nodes (not seconds, so a busy machine gives the same stack)."""

from __future__ import annotations

import numpy as np

from linkfab.errors import LayeringError
from linkfab.layering.problem import (
    Problem,
    Solution,
    cliques,
    lower_bound,
    max_layers,
    pair_gaps,
    pin_margin,
    spread,
    total_span,
    violations,
)

SPAN_NODES = 10_000  # search nodes for the least span, once the count is known
_HEURISTIC_ORDERS = 8


# -- heuristic -------------------------------------------------------------------------------


def heuristic(prob: Problem, orders: int = _HEURISTIC_ORDERS) -> np.ndarray | None:
    """Greedy insertion, best (count, span) of a few orders; None if every order fails.

    Each component in turn goes on the existing layer or into the new layer (inserted
    anywhere above the highest pinned layer) that keeps the partial stack valid with the
    fewest layers, then the least pin span. Orders: most constrained first, then seeded
    random permutations."""
    C = len(prob.comps)
    deg = np.zeros(C)
    np.add.at(deg, prob.edges.ravel(), 1)
    np.add.at(deg, prob.blocks[:, 1], 1)
    first = sorted(range(C), key=lambda c: (-deg[c], c))
    rng = np.random.default_rng(0)
    tries = [first] + [list(rng.permutation(C)) for _ in range(orders - 1)]
    best, best_cost = None, None
    for order in tries:
        l = _greedy(prob, order)
        if l is None:
            continue
        cost = (int(l.max()) + 1, total_span(prob, l))
        if best_cost is None or cost < best_cost:
            best, best_cost = l, cost
    return best


def _greedy(prob: Problem, order) -> np.ndarray | None:
    C = len(prob.comps)
    l = np.full(C, -1)
    for c, k in prob.pinned.items():
        l[c] = k
    floor = max(prob.pinned.values()) + 1 if prob.pinned else 0
    for c in order:
        if c in prob.pinned:
            continue
        top = int(l.max()) + 1
        best, best_cost = None, None
        options = [(k, False) for k in range(top)] + [(k, True) for k in range(floor, top + 1)]
        for k, insert in options:
            t = l.copy()
            if insert:
                t[t >= k] += 1
            t[c] = k
            if any(violations(prob, t)):
                continue
            placed = t >= 0
            span = sum(
                int(t[m][placed[m]].max() - t[m][placed[m]].min())
                for m in prob.members
                if placed[m].any()
            )
            cost = (int(t.max()) + 1, span)
            if best_cost is None or cost < best_cost:
                best, best_cost = t, cost
        if best is None:
            return None
        l = best
    return compact(prob, l)


def compact(prob: Problem, l: np.ndarray) -> np.ndarray:
    """Drop empty layers above the highest pinned one, from the top down, each only if
    the stack stays valid (without hardware margins it always does: the order is kept)."""
    floor = max(prob.pinned.values()) + 1 if prob.pinned else 0
    l = np.array(l)
    for k in range(int(l.max()), floor - 1, -1):
        if (l == k).any():
            continue
        t = np.where(l > k, l - 1, l)
        if spread(prob) == 1 or not any(violations(prob, t)):
            l = t
    return l


# -- exact: search with pruning ------------------------------------------------------------------


class Budget:
    """Search nodes left, shared by the searches of one job; `Search` stops (`_Timeout`)
    when they are spent."""

    def __init__(self, nodes: int):
        self.left = nodes

    @property
    def spent(self) -> bool:
        return self.left <= 0

    def take(self, limit: int) -> Budget:
        """A budget of at most `limit` of these nodes, which spends them here too."""
        return _Part(self, limit)


class _Part(Budget):
    def __init__(self, whole: Budget, limit: int):
        self.whole, self._left = whole, min(limit, whole.left)

    @property
    def left(self) -> int:  # type: ignore[override]
        return self._left

    @left.setter
    def left(self, v: int) -> None:
        self.whole.left -= self._left - v
        self._left = v


class _Timeout(Exception):
    pass


class _Found(Exception):
    pass


class Search:
    """Depth-first search over the layers of the components, with K layers.

    Domains are bit sets of layers. Propagation on every fixed component: conflicting
    neighbours lose its layer; a blocked component and the members of the pin stay on
    one side of each other; cliques of the conflict graph need as many layers as members
    (Hall). Branching on the smallest domain; the mirror image of a stack is a stack when
    every pin's hardware reaches as far up as down, so then, without pinned layers, the
    first branch takes only the lower half. With `optimise`,
    branch and bound on the pin span (lower bound per pin: the members' domains, and
    |members| − 1 since they share the pin's joint)."""

    def __init__(self, prob: Problem, K: int, budget: Budget):
        C = len(prob.comps)
        self.C, self.K, self.budget, self.nodes = C, K, budget, 0
        self.nbr: list[list[int]] = [[] for _ in range(C)]
        for a, b in prob.edges.tolist():
            self.nbr[a].append(b)
            self.nbr[b].append(a)
        self.blocks = [(tuple(prob.members[p].tolist()), int(d), pin_margin(prob, p))
                       for p, d in prob.blocks.tolist()]
        self.as_d: list[list[int]] = [[] for _ in range(C)]
        self.as_m: list[list[int]] = [[] for _ in range(C)]
        for i, (M, d, _) in enumerate(self.blocks):
            self.as_d[d].append(i)
            for m in M:
                self.as_m[m].append(i)
        self.full = (1 << K) - 1
        self.above = [self.full & ~((1 << (v + 1)) - 1) for v in range(K)]  # layers > v
        self.below = [(1 << v) - 1 for v in range(K)]  # layers < v
        self.cliques = [tuple(c) for c in cliques(prob)]
        self.members = [tuple(m.tolist()) for m in prob.members]
        self.deg = [len(self.nbr[c]) + len(self.as_d[c]) + len(self.as_m[c]) for c in range(C)]
        self.pinned = dict(prob.pinned)
        self.symmetric = all(a == b for a, b in prob.margin)
        # pin pairs, seen from each member: (own members, other members, g_own_below,
        # g_other_below)
        self.as_p: list[list[tuple]] = [[] for _ in range(C)]
        for p, q in prob.pairs.tolist():
            A, B = tuple(prob.members[p].tolist()), tuple(prob.members[q].tolist())
            g_ab, g_ba = pair_gaps(prob, p, q)
            for m in A:
                self.as_p[m].append((A, B, g_ab, g_ba))
            for m in B:
                self.as_p[m].append((B, A, g_ba, g_ab))
            for m in set(A) | set(B):
                self.deg[m] += 1

    def solve(self, optimise: bool, hint=None, bound: int | None = None):
        """(best layers or None, complete). Feasibility: the first stack found; optimise:
        the least span below `bound`. complete=False when the budget ran out."""
        dom, val = [self.full] * self.C, [-1] * self.C
        queue = []
        for c, k in self.pinned.items():
            if k >= self.K:
                return None, True
            dom[c], val[c] = 1 << k, k
            queue.append(c)
        self.best, self.best_span = None, (bound if bound is not None else 1 << 30)
        self.optimise, self.hint = optimise, hint
        if not self._propagate(dom, val, queue):
            return None, True
        try:
            self._dfs(dom, val, not self.pinned and self.symmetric)
        except _Timeout:
            return self.best, False
        except _Found:
            pass
        return self.best, True

    def _propagate(self, dom: list[int], val: list[int], queue: list[int]) -> bool:
        nbr, blocks, above, below, full = self.nbr, self.blocks, self.above, self.below, self.full

        def gt(x: int) -> int:  # layers > x
            return full if x < 0 else 0 if x >= self.K - 1 else above[x]

        def lt(x: int) -> int:  # layers < x
            return 0 if x <= 0 else full if x >= self.K else below[x]

        def restrict(x: int, mask: int) -> bool:
            dx = dom[x]
            nd = dx & mask
            if nd == dx:
                return True
            if not nd:
                return False
            dom[x] = nd
            if val[x] < 0 and nd & (nd - 1) == 0:
                val[x] = nd.bit_length() - 1
                queue.append(x)
            return True

        while queue:
            c = queue.pop()
            v = val[c]
            nb = ~(1 << v)
            for n in nbr[c]:
                if not restrict(n, nb):
                    return False
            for b in self.as_d[c]:  # c is blocked by the pin: members all on one side,
                M, _, (eb, ea) = blocks[b]  # beyond the hardware's reach
                away = lt(v - ea) | gt(v + eb)
                side = 0
                for m in M:
                    if not restrict(m, away):
                        return False
                    if dom[m] & ~above[v] == 0:
                        side = 1
                    elif dom[m] & ~below[v] == 0:
                        side = -1
                if side:
                    mask = gt(v + eb) if side > 0 else lt(v - ea)
                    for m in M:
                        if not restrict(m, mask):
                            return False
            for b in self.as_m[c]:  # c is a member of a pin that blocks d
                M, d, (eb, ea) = blocks[b]
                vd = val[d]
                if vd >= 0:
                    if not (v > vd + eb or v < vd - ea):
                        return False
                    mask = gt(vd + eb) if v > vd else lt(vd - ea)
                    for m in M:
                        if not restrict(m, mask):
                            return False
                else:
                    lo = hi = v
                    for m in M:
                        vm = val[m]
                        if vm >= 0:
                            lo, hi = min(lo, vm), max(hi, vm)
                    if not restrict(d, lt(lo - eb) | gt(hi + ea)):
                        return False
            for A, B, g_ab, g_ba in self.as_p[c]:  # pin stacks of A and B apart
                fa = [val[m] for m in A if val[m] >= 0]
                fb = [val[m] for m in B if val[m] >= 0]
                lo, hi = min(fa), max(fa)
                if fb:
                    if min(fb) - hi > g_ab:  # A below B
                        ma, mb = lt(min(fb) - g_ab), gt(hi + g_ab)
                    elif lo - max(fb) > g_ba:  # B below A
                        ma, mb = gt(max(fb) + g_ba), lt(lo - g_ba)
                    else:
                        return False
                    for m in A:
                        if not restrict(m, ma):
                            return False
                else:
                    mb = lt(lo - g_ba) | gt(hi + g_ab)
                for m in B:
                    if not restrict(m, mb):
                        return False
        for Q in self.cliques:
            u = 0
            for m in Q:
                u |= dom[m]
            if u.bit_count() < len(Q):
                return False
        return True

    def _span_bound(self, dom: list[int]) -> int:
        tot = 0
        for M in self.members:  # span >= (max of lowest layers) - (min of highest layers)
            lo_max, hi_min = 0, 1 << 30
            for m in M:
                d = dom[m]
                a, b = (d & -d).bit_length(), d.bit_length()
                lo_max = max(lo_max, a)
                hi_min = min(hi_min, b)
            r, n = lo_max - hi_min, len(M) - 1
            tot += max(n, r)
        return tot

    def _dfs(self, dom: list[int], val: list[int], mirror: bool) -> None:
        self.nodes += 1
        self.budget.left -= 1
        if self.budget.left < 0:
            raise _Timeout
        if self.optimise and self._span_bound(dom) >= self.best_span:
            return
        c, key = -1, None
        for x in range(self.C):
            if val[x] < 0:
                k = (dom[x].bit_count(), -self.deg[x])
                if key is None or k < key:
                    c, key = x, k
        if c < 0:
            span = sum(max(val[m] for m in M) - min(val[m] for m in M) for M in self.members)
            if span < self.best_span:
                self.best, self.best_span = np.array(val), span
                if not self.optimise:
                    raise _Found
            return
        values = [v for v in range(self.K) if dom[c] >> v & 1]
        if mirror:
            values = [v for v in values if v <= self.K - 1 - v]
        if self.hint is not None and int(self.hint[c]) in values:
            values.remove(int(self.hint[c]))
            values.insert(0, int(self.hint[c]))
        for v in values:
            d2, v2 = list(dom), list(val)
            d2[c], v2[c] = 1 << v, v
            if self._propagate(d2, v2, [c]):
                self._dfs(d2, v2, False)


def exact_search(prob: Problem, order: np.ndarray | None, budget: Budget) -> Solution | None:
    """Fewest layers (each K from the clique bound up decided by `Search`), then the
    least span at that K. None if no stack exists (with up to `max_layers` layers, which is
    enough). If the budget runs out first, the greedy heuristic (or, without
    pinned layers, `order`) is used."""
    lbound, kmax = lower_bound(prob), max_layers(prob)
    if prob.pinned:
        sol, complete = Search(prob, kmax, budget).solve(False)
        if sol is None and complete:
            return None
    best, proven = None, True
    for k in range(lbound, kmax + 1):
        best, complete = Search(prob, k, budget).solve(False)
        if best is not None:
            break
        if not complete:
            proven = False
            break
    if best is None:
        if proven:
            return None
        best = heuristic(prob)
        if best is None and not prob.pinned and order is not None:
            best = compact(prob, order * spread(prob))
        if best is None:
            raise LayeringError(  # pragma: no cover - needs a search timeout
                "no stack found within the search budget under the pinned layers"
            )
        return Solution(best, int(best.max()) + 1 <= lbound, False, "heuristic")
    K = int(best.max()) + 1
    sol, complete = Search(prob, K, budget.take(SPAN_NODES)).solve(True, hint=best, bound=total_span(prob, best))
    if sol is not None:
        best = sol
    return Solution(compact(prob, best), True, complete, "search")


