"""The adaptive search after the screening: differential evolution over the varied
coordinates, a whole generation evaluated by one batched simulate.

The random screening samples the ranges evenly; the best of it are starts of basins,
not their bottoms. A few generations of DE/current-to-pbest/1/bin (JADE's mutation,
with each trial's F and CR drawn about 0.5 and 0.9) move the best `population` screened
variants into their basins and between them: trial = x + F·(x_pbest − x) + F·(x_r1 −
x_r2), each coordinate crossed with probability CR, pulled back halfway to x where it
leaves its range, kept when it scores no worse. Deterministic for the spec's seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from linkfab.synthesis.screen import screen_values
from linkfab.synthesis.spec import Bound

PBEST = 0.1  # the mutation's "p": its best fraction of the population


@dataclass(frozen=True)
class Evolved:
    """The final population: values (P, V) and score (P,; inf where not kept), best
    first; evaluated: designs evaluated; calls: batched simulates."""

    values: np.ndarray
    score: np.ndarray
    evaluated: int
    calls: int


def evolve(bound: Bound, values: np.ndarray, score: np.ndarray, generations: int,
           seed: int = 0) -> Evolved:
    """Evolve the population `values` (P, V) with scores `score` (P,) for `generations`."""
    rng = np.random.default_rng([seed, 0x5EED])
    pop = np.array(values, float)
    f = np.where(np.isfinite(score), score, np.inf)
    P, V = pop.shape
    lo, hi = bound.lo, bound.hi
    top = max(2, int(round(PBEST * P)))
    evaluated = calls = 0
    for _ in range(generations):
        best = np.argsort(f, kind="stable")[:top]
        F = np.clip(rng.normal(0.5, 0.15, (P, 1)), 0.1, 1.0)
        CR = np.clip(rng.normal(0.9, 0.05, (P, 1)), 0.0, 1.0)
        r1 = (np.arange(P) + rng.integers(1, P, P)) % P  # ≠ i
        r2 = (r1 + rng.integers(1, P, P)) % P  # ≠ r1 (may equal i: rare, harmless)
        pb = pop[best[rng.integers(0, top, P)]]
        mutant = pop + F * (pb - pop) + F * (pop[r1] - pop[r2])
        cross = rng.random((P, V)) < CR
        cross[np.arange(P), rng.integers(0, V, P)] = True
        trial = np.where(cross, mutant, pop)
        trial = np.where(trial < lo, 0.5 * (lo + pop), trial)
        trial = np.where(trial > hi, 0.5 * (hi + pop), trial)
        ft = np.empty(P)
        for a in range(0, P, bound.spec.chunk):
            ft[a:a + bound.spec.chunk] = screen_values(bound, trial[a:a + bound.spec.chunk]).score
            calls += 1
        ft = np.where(np.isfinite(ft), ft, np.inf)
        evaluated += P
        win = ft <= f
        pop[win], f[win] = trial[win], ft[win]
    order = np.argsort(f, kind="stable")
    return Evolved(pop[order], f[order], evaluated, calls)
