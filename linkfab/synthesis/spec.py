"""The sweep and synthesis specification (TOML): which joint coordinates vary over which
ranges, how the variants are drawn (a grid, or uniformly at random with a seed), what
makes a variant feasible, and the objectives that score it. A synthesis file adds the
refinement: the edit tables of `linkfab edit` ([[target]], [[preserve]], [enclosure],
[limits], [solver]) and a [refine] table.

Structure and values are checked here; `bind` checks them against the design (joint
names, the variant count) and turns them into index arrays.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from linkfab.editing.spec import EditSpec, spec_from_dict
from linkfab.errors import DesignError
from linkfab.model.design import MAX_COORD, Linkage
from linkfab.model.tomlio import ErrorAt, no_unknown, number, parse, read_text

MAX_VARIANTS = 1_000_000
"""Variants a spec may ask for without `force` (the sweep's memory and time)."""
HARD_MAX_VARIANTS = 10**9
"""Variants a spec may never ask for (even with `force`: indices and files)."""
DEFAULT_MARGIN = 0.01
DEFAULT_CHUNK = 2048
MAX_KEEP = 1000

OBJECTIVES = ("curve", "points", "stride", "step_height", "flatness", "area", "margin")
"""Objective kinds; see `Objective`."""
_PATH_KINDS = ("curve", "points", "stride", "step_height", "flatness")

_SWEEP_KEYS = {"method", "count", "seed", "steps", "samples", "margin", "keep", "chunk",
               "lengths"}
_VARY_KEYS = {"joint", "x", "y", "dx", "dy", "steps"}
_OBJECTIVE_KEYS = {"kind", "joint", "joints", "points", "closed", "measure", "goal",
                   "target", "weight"}
_REFINE_KEYS = {"best", "within", "population", "generations", "minimax"}
_EDIT_KEYS = {"target", "preserve", "move", "enclosure", "limits", "solver"}
_TOP_SWEEP = {"sweep", "vary", "objective"}
_TOP_SYNTH = _TOP_SWEEP | {"refine"} | _EDIT_KEYS


class SpecError(DesignError):
    """A sweep or synthesis specification is invalid (exit 2)."""


@dataclass(frozen=True)
class Vary:
    """Joint `joint`'s coordinates vary: `x`, `y` absolute ranges [lo, hi] (mm), or
    `dx`, `dy` ranges relative to the design's x̄; `steps` grid points per range
    (default: the sweep's). A coordinate without a range keeps its value."""

    joint: str
    x: tuple[float, float] | None = None
    y: tuple[float, float] | None = None
    relative: tuple[bool, bool] = (False, False)
    steps: int | None = None


@dataclass(frozen=True)
class Objective:
    """One score of a variant (lower is better after `goal`), vectorised over variants.

    Kinds (the `joint`'s path over the cycle unless said otherwise):
        curve: distance to the target curve `points` (at least 3), closed (default) or
            open, matched up to phase: both are resampled by arc length and compared at
            the best start; `measure` "mean" (default) or "max" distance, mm.
        points: distance of each of `points` from the path (the closed polyline
            through the samples), in any order; `measure` "max" (default) or "mean", mm.
        stride: the foot's stride (its ground phase, as `kinematics.gait`), mm.
        step_height: the foot path's height above its lowest point, mm.
        flatness: the RMS height of the ground phase's samples about their mean, mm.
        area: the area of the bounding box of `joints` (default all) over the cycle, mm².
        margin: the smallest 1 − |t| over the cycle.
    `goal`: "min" (default for distances, flatness, area), "max" (default for stride,
    step height, margin) or a number (the value should be that: |value − target|).
    The score of a variant is Σ weight·s, s = value, −value or |value − target|.
    """

    kind: str
    joint: str | None = None
    joints: tuple[str, ...] | None = None
    points: tuple[tuple[float, float], ...] = ()
    closed: bool = True
    measure: str = "mean"
    goal: str = "min"
    target: float | None = None
    weight: float = 1.0

    @property
    def name(self) -> str:
        return f"{self.kind}_{self.joint}" if self.joint else self.kind


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep specification (structure checked; `bind` checks it against a
    design).

    Attributes:
        method: "grid" or "random"; count, seed: the random variants; steps: the grid's
            points per range (a Vary may set its own).
        samples: motion samples per variant (None: the design's).
        margin: a variant is feasible when its cycle completes with 1 − |t| ≥ margin.
        lengths: [shortest, longest] distance of any two joints of one component, or
            None (no bound).
        keep: the best K feasible variants written as design files.
        chunk: variants per task.
        vary, objectives: the varied coordinates and the scores.
        edit: the refinement's edit tables (synthesis only), refine_best: how many of the
            best screened variants are refined; refine_within: joints whose [[vary]]
            ranges bound the refined designs too (a result outside is refused).
        refine_population, refine_generations: the adaptive search after the screening
            (`evolve`): this many of the best screened variants evolved for this many
            generations (0: none).
        refine_minimax: refine the starts by the largest distance of each target's
            points from its path (`minimax`) before the editor.
    """

    vary: tuple[Vary, ...]
    objectives: tuple[Objective, ...]
    method: str = "random"
    count: int = 1000
    seed: int = 0
    steps: int = 5
    samples: int | None = None
    margin: float = DEFAULT_MARGIN
    lengths: tuple[float, float] | None = None
    keep: int = 10
    chunk: int = DEFAULT_CHUNK
    edit: EditSpec | None = None
    refine_best: int = 4
    refine_within: tuple[str, ...] = ()
    source: str = "<dict>"
    refine_population: int = 0
    refine_generations: int = 0
    refine_minimax: bool = False


def read_sweep(path: str | Path, synthesis: bool = False) -> SweepSpec:
    """Read a sweep (or, with `synthesis`, a synthesis) file.

    Raises:
        SpecError: missing file, malformed TOML, unknown keys, bad values (named).
    """
    text = read_text(path, "sweep" if not synthesis else "synthesis", SpecError)
    return sweep_from_dict(parse(text, str(path), SpecError), str(path), synthesis)


def sweep_from_dict(data: Mapping[str, Any], source: str = "<dict>",
                    synthesis: bool = False) -> SweepSpec:
    """A SweepSpec from the parsed TOML structure."""
    err = ErrorAt(source, SpecError)
    if not isinstance(data, Mapping):
        err("the specification must be a TOML table")
    no_unknown(err, data, _TOP_SYNTH if synthesis else _TOP_SWEEP, "top level")
    sw = data.get("sweep", {})
    if not isinstance(sw, Mapping):
        err("[sweep] must be a table")
    no_unknown(err, sw, _SWEEP_KEYS, "[sweep]")
    method = sw.get("method", "random")
    if method not in ("grid", "random"):
        err(f"[sweep] method must be 'grid' or 'random', got {method!r}")
    count = _int(err, sw.get("count", 1000), "[sweep] count", 1)
    seed = _int(err, sw.get("seed", 0), "[sweep] seed", 0)
    steps = _int(err, sw.get("steps", 5), "[sweep] steps", 1)
    samples = None if "samples" not in sw else _int(err, sw["samples"], "[sweep] samples", 1)
    margin = number(err, sw.get("margin", DEFAULT_MARGIN), "[sweep] margin")
    if not 0.0 <= margin < 1.0:
        err(f"[sweep] margin must be in [0, 1) (the smallest 1 - |t| kept), got {margin:g}")
    keep = _int(err, sw.get("keep", 10), "[sweep] keep", 0)
    if keep > MAX_KEEP:
        err(f"[sweep] keep = {keep}: at most {MAX_KEEP} design files are written")
    chunk = _int(err, sw.get("chunk", DEFAULT_CHUNK), "[sweep] chunk", 1)
    lengths = None
    if "lengths" in sw:
        lengths = _range(err, sw["lengths"], "[sweep] lengths")
        if lengths[0] < 0:
            err(f"[sweep] lengths must be [shortest, longest] with 0 <= shortest, got "
                f"{list(lengths)}")
    vary = tuple(_vary(err, v, i) for i, v in enumerate(_array(err, data, "vary")))
    if not vary:
        err("no [[vary]]: name at least one joint coordinate to vary")
    objectives = tuple(_objective(err, o, i)
                       for i, o in enumerate(_array(err, data, "objective")))
    edit, best, within = None, 4, ()
    population = generations = 0
    minimax = False
    if synthesis:
        edit_part = {k: data[k] for k in _EDIT_KEYS if k in data}
        if not (edit_part.get("target") or edit_part.get("preserve") or
                edit_part.get("enclosure")):
            err("a synthesis needs goals for its refinement: [[target]], [[preserve]] or "
                "[enclosure] (as in an edit file)")
        if "move" in edit_part:
            err("[[move]] has no place in a synthesis (the screening moves the joints)")
        edit = spec_from_dict(edit_part, source=source)
        rf = data.get("refine", {})
        if not isinstance(rf, Mapping):
            err("[refine] must be a table")
        no_unknown(err, rf, _REFINE_KEYS, "[refine]")
        best = _int(err, rf.get("best", 4), "[refine] best", 1)
        within = rf.get("within", [])
        if not isinstance(within, list) or not all(isinstance(j, str) for j in within):
            err(f"[refine] within must be a list of joint names, got {within!r}")
        missing = [j for j in within if j not in {v.joint for v in vary}]
        if missing:
            err(f"[refine] within: joint '{missing[0]}' has no [[vary]] range")
        within = tuple(within)
        population = _int(err, rf.get("population", 0), "[refine] population", 0)
        generations = _int(err, rf.get("generations", 0), "[refine] generations", 0)
        if generations and population < 4:
            err(f"[refine] generations needs a population of at least 4, got {population}")
        minimax = rf.get("minimax", False)
        if not isinstance(minimax, bool):
            err(f"[refine] minimax must be true or false, got {minimax!r}")
        if minimax and not any(t.samples is None for t in edit.targets):
            err("[refine] minimax needs a [[target]] without samples (each point bound to "
                "its closest point of the path)")
        if not objectives:  # score the screening by the refinement's targets
            objectives = tuple(
                Objective("points", t.joint, points=t.points, measure="max")
                for t in edit.targets)
    if not objectives:
        err("no [[objective]]: give at least one (curve, points, stride, step_height, "
            "flatness, area, margin)")
    return SweepSpec(vary, objectives, method, count, seed, steps, samples, margin, lengths,
                     keep, chunk, edit, best, within, source, population, generations,
                     minimax)


def _array(err: ErrorAt, data: Mapping, key: str) -> list:
    v = data.get(key, [])
    if not isinstance(v, list) or not all(isinstance(t, Mapping) for t in v):
        err(f"'{key}' must be an array of tables [[{key}]]")
    return v


def _int(err: ErrorAt, v: Any, what: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        err(f"{what} must be an integer >= {lo}, got {v!r}")
    return int(v)


def _range(err: ErrorAt, v: Any, what: str) -> tuple[float, float]:
    """[lo, hi] with finite lo < hi (an empty or reversed range is refused)."""
    if not isinstance(v, list) or len(v) != 2:
        err(f"{what} must be a range [lo, hi], got {v!r}")
    lo, hi = number(err, v[0], f"{what}[0]"), number(err, v[1], f"{what}[1]")
    if not lo < hi:
        err(f"{what} = [{lo:g}, {hi:g}] is an empty range: it needs lo < hi")
    return lo, hi


def _vary(err: ErrorAt, v: Mapping, i: int) -> Vary:
    where = f"[[vary]] #{i + 1}"
    no_unknown(err, v, _VARY_KEYS, where)
    if not isinstance(v.get("joint"), str):
        err(f"{where}: missing or non-string 'joint'")
    rng: list = [None, None]
    rel = [False, False]
    for c, axis in enumerate("xy"):
        if axis in v and "d" + axis in v:
            err(f"{where}: give either {axis} (absolute) or d{axis} (relative), not both")
        for key, relative in ((axis, False), ("d" + axis, True)):
            if key in v:
                rng[c] = _range(err, v[key], f"{where} {key}")
                rel[c] = relative
                if not relative and max(abs(rng[c][0]), abs(rng[c][1])) > MAX_COORD:
                    err(f"{where} {key} reaches beyond ±{MAX_COORD:g} mm")
    if rng == [None, None]:
        err(f"{where}: give a range for x, y, dx or dy")
    steps = None if "steps" not in v else _int(err, v["steps"], f"{where} steps", 1)
    return Vary(v["joint"], rng[0], rng[1], (rel[0], rel[1]), steps)


def _objective(err: ErrorAt, o: Mapping, i: int) -> Objective:
    where = f"[[objective]] #{i + 1}"
    no_unknown(err, o, _OBJECTIVE_KEYS, where)
    kind = o.get("kind")
    if kind not in OBJECTIVES:
        err(f"{where}: kind must be one of {', '.join(OBJECTIVES)}, got {kind!r}")
    joint = o.get("joint")
    if kind in _PATH_KINDS and not isinstance(joint, str):
        err(f"{where}: {kind} needs 'joint' (the joint whose path it scores)")
    if kind not in _PATH_KINDS and joint is not None:
        err(f"{where}: {kind} takes no 'joint'" + (" (use 'joints')" if kind == "area" else ""))
    joints = None
    if "joints" in o:
        if kind != "area":
            err(f"{where}: only area takes 'joints'")
        js = o["joints"]
        if not isinstance(js, list) or not js or not all(isinstance(j, str) for j in js):
            err(f"{where}: 'joints' must be a non-empty list of joint names")
        joints = tuple(js)
    points: tuple = ()
    if kind in ("curve", "points"):
        pts = o.get("points")
        if not isinstance(pts, list):
            err(f"{where}: {kind} needs 'points', a list of [x, y]")
        if len(pts) < 3:
            err(f"{where}: the target has {len(pts)} point(s): a target curve needs at least 3")
        points = tuple(_point(err, p, f"{where} points[{a}]") for a, p in enumerate(pts))
    elif "points" in o:
        err(f"{where}: only curve and points take 'points'")
    closed = o.get("closed", True)
    if not isinstance(closed, bool):
        err(f"{where}: closed must be true or false, got {closed!r}")
    if "closed" in o and kind != "curve":
        err(f"{where}: only curve takes 'closed'")
    measure = o.get("measure", "max" if kind == "points" else "mean")
    if measure not in ("mean", "max"):
        err(f"{where}: measure must be 'mean' or 'max', got {measure!r}")
    if "measure" in o and kind not in ("curve", "points"):
        err(f"{where}: only curve and points take 'measure'")
    goal = o.get("goal", "max" if kind in ("stride", "step_height", "margin") else "min")
    target = None
    if isinstance(goal, bool) or not isinstance(goal, (str, int, float)) or (
            isinstance(goal, str) and goal not in ("min", "max")):
        err(f"{where}: goal must be 'min', 'max' or a number, got {goal!r}")
    if not isinstance(goal, str):
        target, goal = number(err, goal, f"{where} goal"), "target"
    weight = number(err, o.get("weight", 1.0), f"{where} weight")
    if weight <= 0:
        err(f"{where}: weight must be > 0, got {weight:g}")
    return Objective(kind, joint, joints, points, closed, measure, goal, target, weight)


def _point(err: ErrorAt, v: Any, what: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        err(f"{what} must be a point [x, y], got {v!r}")
    return (number(err, v[0], what), number(err, v[1], what))


# -- bound to a design -------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Bound:
    """A SweepSpec checked against a design: the V varied coordinates as (joint index,
    axis) with their ranges and grid points, and the variant count.

    Attributes:
        spec, linkage: the spec and the design.
        cols: (V, 2) int: joint index and axis (0 x, 1 y) of each variable.
        lo, hi: (V,) absolute ranges (relative ones added to the design's x̄).
        steps: (V,) grid points per variable.
        total: the number of variants.
        names: (V,) column names, "C.x".
    """

    spec: SweepSpec
    linkage: Linkage
    cols: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    steps: np.ndarray
    total: int
    names: tuple[str, ...] = field(default=())

    @property
    def V(self) -> int:
        return len(self.cols)


def bind(spec: SweepSpec, linkage: Linkage, force: bool = False) -> Bound:
    """Check `spec` against `linkage`: every joint named exists, no coordinate is varied
    twice, and the variant count is at most MAX_VARIANTS (unless `force`).

    Raises:
        SpecError: an unknown joint (named, with the design's joints), a coordinate
            varied twice, too many variants, a bad objective joint.
    """
    err = ErrorAt(spec.source, SpecError)
    names = linkage.joint_names

    def known(j: str, where: str) -> int:
        if j not in names:
            err(f"{where}: joint '{j}' is not a joint of {linkage.source} "
                f"(joints: {', '.join(names)})")
        return names.index(j)

    cols, lo, hi, steps, labels = [], [], [], [], []
    for i, v in enumerate(spec.vary):
        k = known(v.joint, f"[[vary]] #{i + 1}")
        for c, r in enumerate((v.x, v.y)):
            if r is None:
                continue
            if (k, c) in cols:
                err(f"[[vary]] #{i + 1}: joint '{v.joint}' {'xy'[c]} is varied twice")
            base = float(linkage.initial[k, c]) if v.relative[c] else 0.0
            a, b = base + r[0], base + r[1]
            if max(abs(a), abs(b)) > MAX_COORD:
                err(f"[[vary]] #{i + 1}: joint '{v.joint}' {'xy'[c]} reaches beyond "
                    f"±{MAX_COORD:g} mm")
            cols.append((k, c))
            lo.append(a)
            hi.append(b)
            steps.append(v.steps or spec.steps)
            labels.append(f"{v.joint}.{'xy'[c]}")
    for i, o in enumerate(spec.objectives):
        for j in ([o.joint] if o.joint else []) + list(o.joints or ()):
            known(j, f"[[objective]] #{i + 1}")
    if spec.method == "grid":
        total = math.prod(steps)
        how = " × ".join(str(s) for s in steps)
    else:
        total, how = spec.count, "count"
    if total > HARD_MAX_VARIANTS or (total > MAX_VARIANTS and not force):
        more = "" if total > HARD_MAX_VARIANTS else " (--force to run it anyway)"
        err(f"the {spec.method} asks for {total:,} variants ({how}): at most "
            f"{MAX_VARIANTS:,} are allowed{more}")
    return Bound(spec, linkage, np.array(cols, dtype=np.intp).reshape(-1, 2),
                 np.array(lo), np.array(hi), np.array(steps, dtype=np.int64), total,
                 tuple(labels))
