"""The edit specification: what `linkfab edit` should change and keep (README, "Editing
a design"). Edit files are TOML; `spec_from_dict` takes the same structure as a dict.
Structure and values are checked here; joint names are checked by `edit.edit`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from linkfab.errors import EditError
from linkfab.model.tomlio import ErrorAt, no_unknown, number, parse, read_text

DEFAULT_TARGET_TOLERANCE = 0.01  # mm
DEFAULT_PRESERVE_TOLERANCE = 0.1  # mm
DEFAULT_ENCLOSURE_TOLERANCE = 0.01  # mm
DEFAULT_MARGIN = 0.01  # smallest 1 − |t|
MAX_MARGIN = 0.5  # 1 − |t| >= 0.5 keeps every triangle's angle within 60°..120° all cycle
MIN_SHRINK = 0.01  # a box of 1 % of the motion's area: below that no parts fit

_TOP_KEYS = {"target", "preserve", "move", "enclosure", "limits", "solver"}
_TARGET_KEYS = {"joint", "points", "samples", "weight", "tolerance"}
_PRESERVE_KEYS = {"joint", "samples", "tolerance", "weight"}
_MOVE_KEYS = {"joint", "to"}
_ENCLOSURE_KEYS = {"min", "max", "shrink", "joints", "weight", "tolerance"}
_LIMITS_KEYS = {"free", "margin", "bar_length"}
_SOLVER_KEYS = {"max_evaluations", "regularization", "rounds"}


# -- the edit specification ------------------------------------------------------------


@dataclass(frozen=True)
class Target:
    """Joint `joint` should pass through `points` (m, 2): at `samples` (m,) if given, else
    each point at its closest sample (re-bound at every evaluation)."""

    joint: str
    points: tuple[tuple[float, float], ...]
    samples: tuple[int, ...] | None = None
    weight: float = 1.0
    tolerance: float = DEFAULT_TARGET_TOLERANCE


@dataclass(frozen=True)
class Preserve:
    """Joint `joint` keeps its original trajectory within `tolerance` mm, over the samples
    a..b inclusive (wrapping past the last sample when a > b), default the whole cycle."""

    joint: str
    samples: tuple[int, int] | None = None
    tolerance: float = DEFAULT_PRESERVE_TOLERANCE
    weight: float = 1.0


@dataclass(frozen=True)
class Move:
    """The user drags joint `joint` to `to` (x̄ of that joint becomes `to` exactly)."""

    joint: str
    to: tuple[float, float]


@dataclass(frozen=True)
class Enclosure:
    """Joints stay inside a box over the whole cycle: the box [min, max], or (`shrink`) a
    box the editor chooses whose area is at most `shrink` × the current motion's box."""

    min: tuple[float, float] | None = None
    max: tuple[float, float] | None = None
    shrink: float | None = None
    joints: tuple[str, ...] | None = None
    weight: float = 1.0
    tolerance: float = DEFAULT_ENCLOSURE_TOLERANCE


@dataclass(frozen=True)
class Limits:
    """What the editor may change: the `free` joints (default every non-fixed joint), the
    smallest `margin` 1 − |t| at any sample, and bounds [lo, hi] on every bar's length."""

    free: tuple[str, ...] | None = None
    margin: float = DEFAULT_MARGIN
    bar_length: tuple[float, float] | None = None


@dataclass(frozen=True)
class SolverSettings:
    """`max_evaluations` residual evaluations per round, `rounds` of penalty continuation
    (weights of unmet goals ×10 per round), `regularization` weight of |x̄ − x̄₀|² (1/mm²)."""

    max_evaluations: int = 200
    regularization: float = 1e-6
    rounds: int = 5


@dataclass(frozen=True)
class EditSpec:
    """A parsed edit specification (structure checked; joint names are checked by `edit`)."""

    targets: tuple[Target, ...] = ()
    preserves: tuple[Preserve, ...] = ()
    moves: tuple[Move, ...] = ()
    enclosure: Enclosure | None = None
    limits: Limits = field(default_factory=Limits)
    solver: SolverSettings = field(default_factory=SolverSettings)
    source: str = "<dict>"


def read_spec(path: str | Path) -> EditSpec:
    """Read an edit file (TOML).

    Raises:
        EditError: missing file, malformed TOML, unknown keys, bad values (named).
    """
    return loads_spec(read_text(path, "edit", EditError), source=str(path))


def loads_spec(text: str, source: str = "<string>") -> EditSpec:
    """Parse edit TOML `text`; `source` names it in error messages."""
    return spec_from_dict(parse(text, source, EditError), source=source)


def spec_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> EditSpec:
    """Build an EditSpec from the parsed TOML structure (as `tomllib` returns it)."""
    err = _Err(source)
    if not isinstance(data, Mapping):
        err("the edit specification must be a TOML table")
    no_unknown(err, data, _TOP_KEYS, "top level")
    targets = tuple(_target(err, t, i) for i, t in enumerate(_array(err, data, "target")))
    preserves = tuple(_preserve(err, p, i) for i, p in enumerate(_array(err, data, "preserve")))
    moves = tuple(_move(err, m, i) for i, m in enumerate(_array(err, data, "move")))
    enclosure = _enclosure(err, data["enclosure"]) if "enclosure" in data else None
    limits = _limits(err, data.get("limits", {}))
    solver = _solver(err, data.get("solver", {}))
    if not (targets or preserves or moves or enclosure):
        err("the edit asks for nothing: give [[target]], [[preserve]], [[move]] or [enclosure]")
    return EditSpec(targets, preserves, moves, enclosure, limits, solver, source)


def _array(err: ErrorAt, data: Mapping, key: str) -> list:
    v = data.get(key, [])
    if not isinstance(v, list) or not all(isinstance(t, Mapping) for t in v):
        err(f"'{key}' must be an array of tables [[{key}]]")
    return v


def _target(err: ErrorAt, t: Mapping, i: int) -> Target:
    where = f"[[target]] #{i + 1}"
    no_unknown(err, t, _TARGET_KEYS, where)
    joint = _name(err, t, where)
    pts = t.get("points")
    if not isinstance(pts, list) or not pts:
        err(f"{where}: 'points' must be a non-empty list of [x, y]")
    points = _plain_points(pts)
    if points is None:  # one of them is not a plain [x, y]: say which
        points = tuple(_point(err, p, f"{where} points[{a}]") for a, p in enumerate(pts))
    samples = None
    if "samples" in t:
        s = t["samples"]
        if not isinstance(s, list) or len(s) != len(points):
            err(f"{where}: 'samples' must list one sample index per point ({len(points)})")
        if all(type(v) is int and v >= 0 for v in s):
            samples = tuple(s)
        else:
            samples = tuple(_index(err, v, f"{where} samples[{a}]") for a, v in enumerate(s))
    weight = _positive(err, t.get("weight", 1.0), f"{where} weight")
    tol = _positive(err, t.get("tolerance", DEFAULT_TARGET_TOLERANCE), f"{where} tolerance")
    return Target(joint, points, samples, weight, tol)


def _preserve(err: ErrorAt, p: Mapping, i: int) -> Preserve:
    where = f"[[preserve]] #{i + 1}"
    no_unknown(err, p, _PRESERVE_KEYS, where)
    joint = _name(err, p, where)
    samples = None
    if "samples" in p:
        s = p["samples"]
        if not isinstance(s, list) or len(s) != 2:
            err(f"{where}: 'samples' must be a range [first, last] of sample indices")
        samples = (
            _index(err, s[0], f"{where} samples[0]"),
            _index(err, s[1], f"{where} samples[1]"),
        )
    tol = _positive(err, p.get("tolerance", DEFAULT_PRESERVE_TOLERANCE), f"{where} tolerance")
    weight = _positive(err, p.get("weight", 1.0), f"{where} weight")
    return Preserve(joint, samples, tol, weight)


def _move(err: ErrorAt, m: Mapping, i: int) -> Move:
    where = f"[[move]] #{i + 1}"
    no_unknown(err, m, _MOVE_KEYS, where)
    joint = _name(err, m, where)
    if "to" not in m:
        err(f"{where}: missing 'to' (the new position [x, y])")
    return Move(joint, _point(err, m["to"], f"{where} to"))


def _enclosure(err: ErrorAt, e: Any) -> Enclosure:
    where = "[enclosure]"
    if not isinstance(e, Mapping):
        err(f"{where} must be a table")
    no_unknown(err, e, _ENCLOSURE_KEYS, where)
    lo = _point(err, e["min"], f"{where} min") if "min" in e else None
    hi = _point(err, e["max"], f"{where} max") if "max" in e else None
    shrink = None
    if "shrink" in e:
        if lo is not None or hi is not None:
            err(f"{where}: give either min and max (a fixed box) or shrink, not both")
        shrink = number(err, e["shrink"], f"{where} shrink")
        if not MIN_SHRINK <= shrink <= 1.0:
            err(
                f"{where} shrink = {shrink:g}: shrink must be in (0, 1] (a fraction of the "
                f"current box area) and at least {MIN_SHRINK:g} (a smaller box leaves no room "
                "for the parts)"
            )
    elif lo is None or hi is None:
        err(f"{where}: needs both 'min' and 'max' [x, y], or 'shrink'")
    else:
        for c, axis in enumerate("xy"):
            if lo[c] >= hi[c]:
                err(f"{where}: min {axis} = {lo[c]} is not below max {axis} = {hi[c]}")
    joints = None
    if "joints" in e:
        joints = _names(err, e["joints"], f"{where} joints")
    weight = _positive(err, e.get("weight", 1.0), f"{where} weight")
    tol = _positive(err, e.get("tolerance", DEFAULT_ENCLOSURE_TOLERANCE), f"{where} tolerance")
    return Enclosure(lo, hi, shrink, joints, weight, tol)


def _limits(err: ErrorAt, lim: Any) -> Limits:
    where = "[limits]"
    if not isinstance(lim, Mapping):
        err(f"{where} must be a table")
    no_unknown(err, lim, _LIMITS_KEYS, where)
    free = _names(err, lim["free"], f"{where} free") if "free" in lim else None
    margin = number(err, lim.get("margin", DEFAULT_MARGIN), f"{where} margin")
    if not 0.0 < margin < 1.0:
        err(
            f"{where}: margin must be in (0, 1) (1 - |t| = 0 is a locking configuration), got {margin}"
        )
    if margin > MAX_MARGIN:
        err(
            f"{where} margin = {margin:g} is above {MAX_MARGIN:g}: 1 - |t| >= {MAX_MARGIN:g} "
            "already keeps every triangle's angle within 60..120 degrees over the whole cycle; "
            "a larger margin is met only by shrinking parts below their pin holes"
        )
    bars = None
    if "bar_length" in lim:
        b = lim["bar_length"]
        if not isinstance(b, list) or len(b) != 2:
            err(f"{where}: bar_length must be [shortest, longest] in mm")
        bars = (
            number(err, b[0], f"{where} bar_length[0]"),
            number(err, b[1], f"{where} bar_length[1]"),
        )
        if not 0.0 <= bars[0] < bars[1]:
            err(f"{where}: bar_length needs 0 <= shortest < longest, got {list(bars)}")
    return Limits(free, margin, bars)


def _solver(err: ErrorAt, s: Any) -> SolverSettings:
    where = "[solver]"
    if not isinstance(s, Mapping):
        err(f"{where} must be a table")
    no_unknown(err, s, _SOLVER_KEYS, where)
    d = SolverSettings()
    me = s.get("max_evaluations", d.max_evaluations)
    rounds = s.get("rounds", d.rounds)
    for key, v in (("max_evaluations", me), ("rounds", rounds)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            err(f"{where} {key} must be a positive integer, got {v!r}")
    reg = number(err, s.get("regularization", d.regularization), f"{where} regularization")
    if reg < 0:
        err(f"{where} regularization must be >= 0, got {reg}")
    return SolverSettings(me, reg, rounds)


def _Err(source: str) -> ErrorAt:
    """Raise EditError prefixed with the edit file."""
    return ErrorAt(source, EditError)


def _positive(err: ErrorAt, v: Any, what: str) -> float:
    x = number(err, v, what)
    if x <= 0:
        err(f"{what} must be > 0, got {x}")
    return x


def _index(err: ErrorAt, v: Any, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        err(f"{what} must be a sample index (an integer >= 0), got {v!r}")
    return int(v)


def _plain_points(pts: list) -> tuple[tuple[float, float], ...] | None:
    """The points if every one is a list of two finite ints or floats, else None: the fast
    path for a target of thousands of points (one message string per point was most of
    an edit's set-up)."""
    out = []
    for p in pts:
        if type(p) is not list or len(p) != 2:
            return None
        x, y = p
        if type(x) not in (int, float) or type(y) not in (int, float):
            return None
        x, y = float(x), float(y)
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        out.append((x, y))
    return tuple(out)


def _point(err: ErrorAt, v: Any, what: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        err(f"{what} must be a point [x, y], got {v!r}")
    return (number(err, v[0], what), number(err, v[1], what))


def _name(err: ErrorAt, t: Mapping, where: str) -> str:
    if not isinstance(t.get("joint"), str):
        err(f"{where}: missing or non-string 'joint'")
    return t["joint"]


def _names(err: ErrorAt, v: Any, what: str) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(j, str) for j in v):
        err(f"{what} must be a list of joint names")
    dup = [j for a, j in enumerate(v) if j in v[:a]]
    if dup:
        err(f"{what} lists joint '{dup[0]}' twice (duplicate name)")
    return tuple(v)


def as_spec(spec: EditSpec | Mapping[str, Any] | str | Path) -> EditSpec:
    """An EditSpec from an EditSpec, a dict of the file structure, or an edit file path."""
    if isinstance(spec, EditSpec):
        return spec
    if isinstance(spec, Mapping):
        return spec_from_dict(spec)
    if isinstance(spec, (str, Path)):
        return read_spec(spec)
    raise EditError(
        f"spec must be an EditSpec, a dict or an edit file path, got {type(spec).__name__}"
    )
