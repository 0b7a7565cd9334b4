"""`synthesize`: a multi-start synthesis. The variants of the spec are screened (as a
sweep), then the best few are refined by the editor (`linkfab.edit`, the exact
derivatives, with the spec's edit tables: the same targets and constraints as `linkfab
edit`), each refinement a task on the engine; the best design of all (refined or
screened) wins.

    screen  every variant, chunk by chunk on the engine → the kept ones, best first
    evolve  ([refine] generations) the best `population` of them evolved by differential
            evolution, a generation per batched simulate (`evolve`)
    polish  ([refine] minimax) the starts refined all at once by the largest distance of
            each target's points from its path, exact derivatives (`minimax`)
    refine  the best `[refine] best` distinct starts → `edit` each → candidates
    choose  each candidate measured by the spec's objectives (the same score) and its
            targets' distances; the lowest score among the feasible ones
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from linkfab.editing.editor import edit, one_blas_thread
from linkfab.editing.spec import EditSpec
from linkfab.editing.writer import edited_toml
from linkfab.errors import LinkfabError
from linkfab.kinematics.motion import simulate
from linkfab.model.design import Linkage, loads
from linkfab.synthesis import minimax
from linkfab.synthesis.engine import Engine, auto_jobs
from linkfab.synthesis.evolve import evolve
from linkfab.synthesis.objectives import point_distance
from linkfab.synthesis.screen import evaluate, lengths_within, scores
from linkfab.synthesis.spec import Bound, SpecError, SweepSpec, bind
from linkfab.synthesis.sweep import Screened, chunks_of, screen_all, variant_linkage


@dataclass(frozen=True)
class Candidate:
    """One design measured for the synthesis.

    Attributes:
        origin: "screened" (a variant as screened), "evolved" (a member of the evolved
            population) or "refined" (after the editor).
        variant: the screened variant it started from (evolved: −1 − its rank in the
            final population).
        text: its design file.
        score: the spec's score (lower is better); objectives: each objective's value.
        margin: smallest 1 − |t| over the cycle.
        target_errors: per [[target]] of the edit, the largest distance of its points
            from the joint's path (the closed polyline through the samples), mm.
        feasible: completes with margin ≥ the spec's and within its length bounds.
        met, message: the editor's verdict (refined candidates).
        evaluations, jacobians: the editor's simulates without and with derivatives.
        seconds: the editor's wall time.
    """

    origin: str
    variant: int
    text: str
    score: float
    objectives: tuple[float, ...]
    margin: float
    target_errors: tuple[float, ...]
    feasible: bool
    met: bool = False
    message: str = ""
    evaluations: int = 0
    jacobians: int = 0
    seconds: float = 0.0


@dataclass(frozen=True)
class SynthesisResult:
    """The outcome of `synthesize`.

    Attributes:
        best: the winning candidate (its `text` is the design file to write).
        candidates: every candidate measured, refined ones first.
        screened: the screening (kept variants and counts).
        times: phase -> seconds ("screen", "evolve" and "polish" when the spec asks,
            "refine", "choose"; the command adds "write").
        spec: the spec.
        counts: what the evolution and the polish evaluated: "evolved" designs in
            "evolve_calls" batched simulates; "polish_calls", "polish_jacobians" batched
            simulates without and with derivatives, over "polished" starts.
    """

    best: Candidate
    candidates: tuple[Candidate, ...]
    screened: Screened
    times: dict = field(default_factory=dict)
    spec: SweepSpec | None = None
    counts: dict = field(default_factory=dict)

    def summary(self) -> str:
        b, spec = self.best, self.spec
        lines = [f"synthesis by {spec.source}: {self.screened.summary()}"]
        n = self.counts
        if n.get("evolved"):
            lines.append(f"  evolved {n['evolved']:,} designs in {n['evolve_calls']} batched "
                         f"simulates ({spec.refine_population} for "
                         f"{spec.refine_generations} generations)")
        if n.get("polished"):
            lines.append(f"  minimax: {n['polished']} starts in {n['polish_calls']} batched "
                         f"simulates + {n['polish_jacobians']} with derivatives")
        refined = [c for c in self.candidates if c.origin == "refined"]
        lines.append(f"  refined {len(refined)} starts with the editor: "
                     f"{sum(c.met for c in refined)} met every goal; "
                     f"{sum(c.evaluations for c in refined)} simulates, "
                     f"{sum(c.jacobians for c in refined)} with derivatives")
        for c in refined:
            errs = ", ".join(f"{e:.4f}" for e in c.target_errors)
            lines.append(f"    {_label(c.variant)}: score {c.score:.6g}, target error "
                         f"{errs or '-'} mm, margin {c.margin:.4f}, {c.seconds:.2f} s, "
                         f"{'met' if c.met else 'not met'}")
        lines.append(f"  best: {b.origin} {_label(b.variant)}, score {b.score:.6g}")
        names = [o.name for o in spec.objectives]
        for n, v in zip(names, b.objectives):
            lines.append(f"    {n:<22}{v:>14.6g}")
        for t, e in zip(spec.edit.targets if spec.edit else (), b.target_errors):
            lines.append(f"    target {t.joint} error   {e:>14.6g} mm (largest distance "
                         f"of its {len(t.points)} points from the path)")
        lines.append(f"    margin min 1-|t|     {b.margin:>14.4f}   (>= {spec.margin:g})")
        lines.append("  time: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.times.items())
                     + f", total {sum(self.times.values()):.2f} s")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        def cand(c: Candidate) -> dict:
            return {"origin": c.origin, "variant": c.variant, "score": c.score,
                    "objectives": list(c.objectives), "margin": c.margin,
                    "target_errors": list(c.target_errors), "feasible": c.feasible,
                    "met": c.met, "message": c.message, "evaluations": c.evaluations,
                    "jacobians": c.jacobians, "seconds": c.seconds}

        s = self.screened
        return {"spec": self.spec.source, "evaluated": s.evaluated, "feasible": s.feasible,
                "kept": s.kept, "best": cand(self.best),
                "candidates": [cand(c) for c in self.candidates],
                "times": dict(self.times), "counts": dict(self.counts)}


def _label(variant: int) -> str:
    """"variant 12" (screened), "evolved design 3" (the evolution's, by rank)."""
    return f"variant {variant}" if variant >= 0 else f"evolved design {-1 - variant}"


def measure(bound: Bound, lk: Linkage, origin: str, variant: int, text: str,
            **extra) -> Candidate:
    """A design measured by the spec's objectives and its edit targets, at the design's
    own samples (those the editor refines with and the file keeps; `[sweep] samples`
    is for the screening)."""
    spec = bound.spec
    m = simulate(lk, strict=False)
    extra_ok = True
    if spec.refine_within:  # these joints stay within their [[vary]] ranges
        sel = np.isin(bound.cols[:, 0], [lk.joint_index(j) for j in spec.refine_within])
        x = lk.initial[bound.cols[sel, 0], bound.cols[sel, 1]]
        extra_ok = bool(np.all((x >= bound.lo[sel] - WITHIN_TOL)
                               & (x <= bound.hi[sel] + WITHIN_TOL)))
    margin = float(np.min(m.margin)) if m.complete and m.triangle_joints else (
        1.0 if m.complete else float("nan"))
    feasible = bool(m.complete and margin >= spec.margin and extra_ok)
    if spec.lengths is not None:
        feasible &= bool(lengths_within(lk, lk.initial[None], spec.lengths)[0])
    if m.complete:
        vals = evaluate(spec, lk, m.positions[None], np.array([margin]), m.closing is not None)
        score = float(scores(spec, vals)[0])
        objs = tuple(float(v) for v in vals[0])
    else:
        score, objs = float("nan"), tuple(float("nan") for _ in spec.objectives)
    errs = tuple(
        float(point_distance(m.positions[None, :, lk.joint_index(t.joint)],
                             np.array(t.points), "max")[0]) if m.complete else float("nan")
        for t in (spec.edit.targets if spec.edit else ()))
    feasible &= bool(np.isfinite(score))
    return Candidate(origin, variant, text, score, objs, margin, errs, feasible, **extra)


WITHIN_TOL = 0.01  # mm a refined coordinate may pass its range by (the editor's tolerance)



def refine_task(text: str, source: str, spec: EditSpec) -> dict:
    """A Dask task: the edit of one start (its design file `text`); the result as plain
    data (a Linkage does not pickle)."""
    lk = loads(text, source=source)
    t0 = time.perf_counter()
    with one_blas_thread():
        res = edit(lk, spec)
    return {"text": res.to_toml(), "met": res.met, "message": res.message,
            "evaluations": res.evaluations, "jacobians": res.iterations,
            "seconds": time.perf_counter() - t0}


SMALL_SCREEN = 4_000_000
"""Variant-samples (variants × samples per variant) that one process screens faster
than a LocalCluster starts (1.5–3 s): with `jobs` None a smaller synthesis runs in this
process."""


def synthesize(linkage: Linkage, spec: SweepSpec, *, jobs: int | None = 1,
               scheduler: str | None = None, force: bool = False,
               progress: bool | None = None) -> SynthesisResult:
    """Screen the variants of `spec`, evolve and polish the best (when the spec asks),
    refine the best few with the editor, choose.

    `jobs`: worker processes of the embedded cluster; None: one per CPU, at most one per
    chunk, and this process alone for a screening under SMALL_SCREEN (1: in process).

    Raises:
        SpecError: the spec does not fit the design, or no variant is feasible.
        EngineError: the engine cannot start.
    """
    if spec.edit is None:
        raise SpecError(f"{spec.source}: a synthesis needs the edit tables of its refinement")
    bound = bind(spec, linkage, force)
    if jobs is None and scheduler is None:
        work = bound.total * (spec.samples or linkage.motion.samples)
        jobs = 1 if work <= SMALL_SCREEN else None
    jobs = auto_jobs(jobs, len(chunks_of(bound)))
    times: dict[str, float] = {}
    counts: dict[str, int] = {}
    with Engine(jobs, scheduler, label="synthesize", progress=progress) as engine:
        t0 = time.perf_counter()
        sc = screen_all(bound, engine)
        times["screen"] = time.perf_counter() - t0
        pool = _pool(bound, sc, times, counts)
        t0 = time.perf_counter()
        count = spec.refine_best * (POLISH_STARTS if spec.refine_minimax else 1)
        starts = _starts(bound, pool, count, distinct=spec.refine_generations > 0)
        if not starts:
            raise SpecError(
                f"{spec.source}: none of the {sc.evaluated:,} variants screened is feasible "
                f"(cycle complete with margin >= {spec.margin:g}, objectives defined); widen "
                "the ranges or draw more variants")
        polished: dict[int, Linkage] = {}
        if spec.refine_minimax:  # polish them all, the editor takes the best
            polished, err = _polish(bound, [lk for _, _, lk in starts], counts)
            order = np.argsort(err, kind="stable")[:spec.refine_best]
            starts = [starts[k] for k in order]
            polished = {a: polished[k] for a, k in enumerate(order) if k in polished}
            times["polish"] = time.perf_counter() - t0
            t0 = time.perf_counter()
        cands = [measure(bound, lk, origin, i, edited_toml(
            linkage, lk, f"linkfab synthesize: {origin} variant {i} of {linkage.source}"))
            for i, origin, lk in starts]
        texts = [edited_toml(linkage, polished[k], f"linkfab synthesize: {c.origin} "
                             f"variant {c.variant} of {linkage.source}, minimax")
                 if k in polished else c.text for k, c in enumerate(cands)]
        refined: dict[int, dict] = {}
        failed: dict[int, str] = {}
        engine.label = "refine"
        engine.run(refine_task, [(text, linkage.source, spec.edit) for text in texts],
                   lambda k, r: refined.__setitem__(k, r),
                   lambda k, why: failed.__setitem__(k, why),
                   lambda k: f"variant {cands[k].variant}")
        times["refine"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = []
    for k, c in enumerate(cands):
        r = refined.get(k)
        if r is None:
            continue
        try:
            lk = loads(r["text"], source=linkage.source)
        except LinkfabError:  # pragma: no cover (the editor writes designs that load)
            continue
        how = "minimax, then the editor" if k in polished else "the editor"
        note = (f"linkfab synthesize of {linkage.source} by {spec.source}: {c.origin} "
                f"variant {c.variant}, refined by {how} ({r['message']})")
        out.append(measure(bound, lk, "refined", c.variant, edited_toml(linkage, lk, note),
                           met=r["met"],
                           message=r["message"], evaluations=r["evaluations"],
                           jacobians=r["jacobians"], seconds=r["seconds"]))
    allc = out + cands
    ok = [c for c in allc if c.feasible]
    best = min(ok or allc, key=lambda c: (c.score, c.origin != "refined"))
    times["choose"] = time.perf_counter() - t0
    return SynthesisResult(best, tuple(allc), sc, times, spec, counts)


@dataclass(frozen=True)
class _Pool:
    """The designs the starts are chosen from, best first: values (P, V), score (P,),
    variant ids (P,) and origins (P,)."""

    values: np.ndarray
    score: np.ndarray
    variant: np.ndarray
    origin: tuple[str, ...]


def _pool(bound: Bound, sc: Screened, times: dict, counts: dict) -> _Pool:
    """The kept variants, and (with [refine] generations) the evolved population ahead
    of them."""
    spec = bound.spec
    kept = slice(0, sc.kept)
    pool = _Pool(sc.values[kept], sc.score[kept], sc.index[kept], ("screened",) * sc.kept)
    if not (spec.refine_generations and sc.kept):
        return pool
    t0 = time.perf_counter()
    P = min(spec.refine_population, sc.kept)
    ev = evolve(bound, sc.values[:P], sc.score[:P], spec.refine_generations, spec.seed)
    counts.update(evolved=ev.evaluated, evolve_calls=ev.calls)
    live = np.isfinite(ev.score)
    values = np.concatenate([ev.values[live], pool.values])
    score = np.concatenate([ev.score[live], pool.score])
    variant = np.concatenate([-1 - np.flatnonzero(live), pool.variant])
    origin = ("evolved",) * int(live.sum()) + pool.origin
    order = np.argsort(score, kind="stable")
    times["evolve"] = time.perf_counter() - t0
    return _Pool(values[order], score[order], variant[order],
                 tuple(origin[i] for i in order))


DISTINCT = 0.02
"""Distinct starts: their varied coordinates differ by at least this fraction of their
ranges (RMS over the coordinates)."""


POLISH_STARTS = 16  # with [refine] minimax, 16 × best starts are polished (p = 4, 16) …
SPLIT, KEEP_AFTER = 2, 2  # … and the best 2 × best of them on (p = 64, 256)


def _polish(bound: Bound, starts: list[Linkage],
            counts: dict) -> tuple[dict[int, Linkage], np.ndarray]:
    """The starts refined by `minimax` (the targets without samples; the edit's free
    joints; the `within` joints in their ranges): (k -> the polished design, rounded to
    1e-6 mm and still feasible, where it is better than start k; the largest distance
    of each, polished or not)."""
    spec, lk = bound.spec, bound.linkage
    ed = spec.edit
    free = ed.limits.free
    if free is None:
        free = tuple(n for n in lk.joint_names if n not in lk.fixed_joints)
    cols = np.array([(lk.joint_index(j), a) for j in free for a in (0, 1)], int)
    lo, hi = np.full(len(cols), -np.inf), np.full(len(cols), np.inf)
    within = {lk.joint_index(j) for j in spec.refine_within}
    for c, (k, a) in enumerate(cols):
        if k in within:
            v = np.flatnonzero((bound.cols[:, 0] == k) & (bound.cols[:, 1] == a))[0]
            lo[c], hi[c] = bound.lo[v], bound.hi[v]
    targets = tuple((lk.joint_index(t.joint), np.array(t.points, float))
                    for t in ed.targets if t.samples is None)
    lengths = spec.lengths if spec.lengths is not None else ed.limits.bar_length
    pb = minimax.Problem(lk, targets, cols, lo, hi, max(spec.margin, ed.limits.margin),
                         lengths)
    X0 = np.stack([s.initial for s in starts])
    with one_blas_thread():
        z = pb.variables(X0)
        z, best, jacobians, calls = minimax.refine(pb, z, stages=minimax.STAGES[:SPLIT])
        keep = np.argsort(best, kind="stable")[:KEEP_AFTER * spec.refine_best]
        z2, best2, j2, c2 = minimax.refine(pb, z[keep], stages=minimax.STAGES[SPLIT:])
        better = best2 < best[keep]
        z[keep[better]], best[keep[better]] = z2[better], best2[better]
        jacobians, calls = jacobians + j2, calls + c2
    counts.update(polished=len(starts), polish_calls=calls + 1, polish_jacobians=jacobians)
    X = pb.designs(z)
    err = minimax.largest(pb, X0)
    out = {}
    for k, s in enumerate(starts):
        if not best[k] < err[k]:
            continue
        new = _valid(s.replace(initial=np.round(X[k], 6)), pb)
        if new is not None:
            out[k] = new
            err[k] = best[k]
    return out, err


def _valid(lk: Linkage, pb) -> Linkage | None:
    """`lk` if it completes its cycle with the margin and the lengths, else None."""
    m = simulate(lk, strict=False)
    return lk if pb.feasible(m, lk.initial[None])[0] else None


def _starts(bound: Bound, pool: _Pool, count: int,
            distinct: bool = False) -> list[tuple[int, str, Linkage]]:
    """The best `count` designs of the pool whose design files are valid (rounded to 1e-6
    mm, still above the margin), in score order: (variant, origin, design). `distinct`:
    skip a design within DISTINCT of one already taken (an evolved population gathers
    in its basins)."""
    out, taken = [], []
    span = np.where(bound.hi > bound.lo, bound.hi - bound.lo, 1.0)
    for r in range(len(pool.score)):
        if len(out) >= count:
            break
        u = (pool.values[r] - bound.lo) / span
        if distinct and any(np.sqrt(np.mean((u - w) ** 2)) < DISTINCT for w in taken):
            continue
        lk = variant_linkage(bound, pool.values[r], bound.spec.margin)
        if lk is not None:
            out.append((int(pool.variant[r]), pool.origin[r], lk))
            taken.append(u)
    return out


__all__ = ["Candidate", "SynthesisResult", "measure", "synthesize"]
