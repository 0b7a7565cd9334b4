"""Machine files: several planar modules on one crankshaft, and the immutable `Machine`.

A machine is a stack of planar modules along the crank axis (z), driven by one motor
through one built-up crankshaft, each module at its own phase. A module is a leg design
(any format-1 design with one motor on a crank bar), or, with ``mirror = true``, a
mirrored pair: the leg and its mirror image about the crank axis (x → 2·x_axis − x, so
every triangle's orientation flips with it) on the same crank throw.

The file (format 1, TOML; unknown keys are refused like in design files)::

    format = 1
    name = "Strandbeest, six Jansen legs"
    [machine]                    # optional
    shaft = "O"                  # the crank-axis joint of every leg (default: its motor's)
    standoffs = [[0, 40], ...]   # optional: standoff centres; default placed automatically
    pivots = "auto"              # fixed pivots as through-"axles", as "posts", or "auto"
    posts = "auto"               # posts in the frame "below" or "above" each module
    [drive]                      # optional: the catalogue motor (default: module 1's)
    motor = "n20"
    [fabrication]                # optional: as in a design; default: the modules' own,
                                 # which must then agree
    [motion]                     # optional
    samples = 360                # default: module 1's
    [[modules]]                  # one per module, bottom (motor side) to top
    design = "../jansen-leg.toml"  # relative to the machine file
    phase = 0.0                  # degrees the module's crank leads the shaft's angle
    mirror = true                # the leg and its mirror image on one throw

The Machine holds one merged `Linkage` of the whole machine (`Machine.linkage`), in which
each module is rebuilt around the crankshaft (names prefixed ``m<k>_``, the mirror image
``m<k>x_``):

- the leg's crank bar is replaced by two crank webs, ``m<k>_web0`` and ``m<k>_web1``, at
  the module's two faces, joined by the throw pin (the leg's crank pin, ``m<k>_<A>``)
  that carries the legs inside the module; web0 is driven (the motor rule), web1 follows
  through the throw pin (a redundant bar the simulation checks);
- the leg's frame is replaced by frame plates ``frame0`` … ``frameN`` (N modules) between
  and outside the modules; frame k carries the main journal ``J<k>`` (a joint on the
  crank axis: J0 is the motor's shaft, J1 … J(N−1) the journals between modules, JN the
  journal end in the top frame), every fixed pivot of every module as a through-axle
  ``axle_<name>`` (supported by every plate: two-sided) where no moving part of any
  module passes over the pivot, else as a post per module (``m<k>_<name>``, glued into
  the frame below the module or above it; held by both plates of its module, a dowel
  flush in each, where only other modules' parts pass over it: `Machine.two_sided`),
  and the standoffs ``S1`` … (pins through every plate, tied by bolts).

Pure data and numpy: no CAD imports.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from linkfab.errors import DesignError, LockupError
from linkfab.kinematics.motion import simulate
from linkfab.model import geometry as geo
from linkfab.model.design import (
    Component,
    Drive,
    Fabrication,
    Linkage,
    MotionSettings,
    Motor,
    from_dict,
    load,
)
from linkfab.model.hardware import fastener, keepout_radius
from linkfab.model.motors import MOTORS
from linkfab.model.tomlio import ErrorAt, no_unknown, number, parse, read_source

FORMAT = 1
MAX_MODULES = 12
TOP_KEYS = {"format", "name", "machine", "drive", "fabrication", "motion", "modules"}
MACHINE_KEYS = {"shaft", "standoffs", "pivots", "posts"}
PIVOTS = ("auto", "axles", "posts")
POST_SIDES = ("auto", "below", "above")
MODULE_KEYS = {"design", "phase", "mirror"}
MOTION_KEYS = {"samples"}
STANDOFFS = 3  # placed automatically
STANDOFF_MARGIN = 1.5  # mm of air between a standoff's disc and any moving part's outline
AXIS_TOL = 1e-6  # mm: two crank axes closer than this are one shaft axis


@dataclass(frozen=True, eq=False)
class Module:
    """One module of a machine.

    Attributes:
        index: 1 (next to the motor) … N (top).
        design: the leg file as written in the machine file; path: that file resolved.
        phase: degrees the module's crank leads the shaft; mirror: a mirrored pair.
        leg: the leg design as read.
        prefix: "m<index>" (the mirror image's joints and parts: prefix + "x").
        components: the module's components in the machine linkage (webs first).
        webs: (web0, web1); frames: (below, above); journals: (J below, J above).
        throw: the throw pin's joint. feet: the module's trace joints (machine names).
        joints: leg joint -> machine joint, for the leg and (mirror) for its image.
    """

    index: int
    design: str
    path: Path
    phase: float
    mirror: bool
    leg: Linkage
    prefix: str
    components: tuple[str, ...]
    webs: tuple[str, str]
    frames: tuple[str, str]
    journals: tuple[str, str]
    throw: str
    feet: tuple[str, ...]
    joints: Mapping[str, str]
    mirror_joints: Mapping[str, str] = field(default_factory=dict)
    posts: tuple[str, ...] = ()

    @property
    def legs(self) -> int:
        return 2 if self.mirror else 1

    @property
    def label(self) -> str:
        """"module 2 (jansen-leg.toml, phase 120°, mirrored pair)", for messages."""
        pair = ", mirrored pair" if self.mirror else ""
        return f"module {self.index} ({self.design}, phase {self.phase:g}°{pair})"


@dataclass(frozen=True, eq=False)
class Machine:
    """An immutable machine: its modules and the merged linkage of the whole stack.

    Attributes:
        name, source, source_sha256: from the file (sha256 of the bytes read).
        modules: bottom (motor side) to top.
        linkage: every module, frame plate, web, axle, standoff and journal as one
            `Linkage` (its `source` is the machine file).
        axis: the crank axis (x, y) in mm. direction: "ccw" or "cw", the shaft's turn.
        frames: frame plate components frame0 … frameN.
        journals: the joints J0 … JN on the axis (J0: the motor shaft).
        axles: fixed pivot joint -> (x, y); standoffs: standoff joint -> (x, y).
        standoffs_given: whether the file placed the standoffs.
        posts: post joint -> (x, y); two_sided: the posts held by both plates of their
            module (the others are glued into the plate on `post_side`).
    """

    name: str
    source: str
    modules: tuple[Module, ...]
    linkage: Linkage
    axis: tuple[float, float]
    direction: str
    frames: tuple[str, ...]
    journals: tuple[str, ...]
    axles: Mapping[str, tuple[float, float]]
    standoffs: Mapping[str, tuple[float, float]]
    standoffs_given: bool = False
    source_sha256: str | None = None
    posts: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    post_side: str = "below"
    post_side_given: bool = False
    rebuild: Any = field(default=None, repr=False)
    two_sided: frozenset[str] = frozenset()

    def with_post_side(self, side: str) -> Machine:
        """The same machine with its posts in the frame plates on the other side of each
        module ("below" or "above")."""
        return replace(self.rebuild(side), source_sha256=self.source_sha256)

    def with_samples(self, samples: int) -> Machine:
        """The same machine simulated and laid out over `samples` uniform samples."""
        lk = self.linkage.replace(motion=replace(self.linkage.motion, samples=samples))
        old = self.rebuild
        return replace(self, linkage=lk,
                       rebuild=None if old is None else (
                           lambda side: old(side).with_samples(samples)))

    @property
    def fabrication(self) -> Fabrication:
        return self.linkage.fabrication

    @property
    def drive(self) -> Drive:
        return self.linkage.drive

    @property
    def feet(self) -> tuple[str, ...]:
        return tuple(f for m in self.modules for f in m.feet)

    def module_of(self, name: str) -> Module | None:
        """The module a machine joint or component belongs to (None: frames, journals,
        axles, standoffs)."""
        for m in self.modules:
            if name in m.components or name == m.throw or name in m.joints.values() or (
                    name in m.mirror_joints.values()) or name in m.posts:
                return m
        return None

    def module_linkage(self, module: Module) -> Linkage:
        """The module alone, between its two frame plates: the linkage its layering is
        found on (frames, webs, legs; the axles and standoffs through its frames)."""
        cache = self.__dict__.setdefault("_sub", {})
        if module.index not in cache:
            cache[module.index] = _sub_linkage(self, module)
        return cache[module.index]


# -- reading -------------------------------------------------------------------------------


def is_machine(path: str | Path) -> bool:
    """Whether the file at `path` is a machine file (a TOML file with `[[modules]]`);
    False for anything unreadable (the design reader reports that)."""
    try:
        text, _ = read_source(path, "design", DesignError)
        data = parse(text, str(path), DesignError)
    except DesignError:
        return False
    return isinstance(data, Mapping) and "modules" in data


def load_machine(path: str | Path) -> Machine:
    """Read and validate a machine file and every leg design it names.

    Raises:
        DesignError: naming the file, the module and the culprit (exit 2).
        LockupError: a module's leg cannot turn a whole cycle (exit 1).
    """
    text, digest = read_source(path, "machine", DesignError)
    m = loads_machine(text, source=str(path), base=Path(path).parent)
    return replace(m, source_sha256=digest)


def loads_machine(text: str, source: str = "<string>", base: str | Path = ".") -> Machine:
    """Parse machine TOML `text`; leg paths are relative to `base`."""
    return machine_from_dict(parse(text, source, DesignError), source, Path(base))


def machine_from_dict(data: Mapping[str, Any], source: str = "<dict>",
                      base: Path = Path(".")) -> Machine:
    """Build a Machine from the parsed TOML structure."""
    err = ErrorAt(source)
    if not isinstance(data, Mapping):
        err("the machine must be a TOML table")
    no_unknown(err, data, TOP_KEYS, "top level")
    fmt = data.get("format")
    if isinstance(fmt, bool) or not isinstance(fmt, int) or fmt != FORMAT:
        err(f"missing or unsupported format {fmt!r}: this linkfab reads format = {FORMAT}")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        err("'name' must be a string of 1 to 200 characters")
    mach = _table(err, data, "machine", MACHINE_KEYS)
    mods = data.get("modules")
    if not isinstance(mods, list) or not mods:
        err("'modules' must be a non-empty array of tables [[modules]]")
    if len(mods) > MAX_MODULES:
        err(f"{len(mods)} modules; at most {MAX_MODULES} are allowed")
    specs = []
    for k, t in enumerate(mods, 1):
        where = f"module {k}"
        if not isinstance(t, Mapping):
            err(f"{where}: expected a table [[modules]]")
        no_unknown(err, t, MODULE_KEYS, where)
        design = t.get("design")
        if not isinstance(design, str) or not design:
            err(f"{where}: missing or non-string 'design' (a leg design file, relative to "
                "the machine file)")
        phase = number(err, t.get("phase", 0.0), f"{where} phase")
        if abs(phase) > 1e6:
            err(f"{where}: phase {phase:g} is outside ±1e6 degrees")
        mirror = t.get("mirror", False)
        if not isinstance(mirror, bool):
            err(f"{where}: mirror must be true or false, got {mirror!r}")
        path = base / design
        try:
            leg = load(path)
        except DesignError as e:
            err(f"{where}: {e}")
        specs.append((k, design, path, phase % 360.0, mirror, leg))

    first = specs[0][5]
    fab, drive = first.fabrication, first.drive
    if "fabrication" in data or "drive" in data:
        probe = {"format": 1, "name": "machine", "joints": {"a": [0.0, 0.0], "b": [1.0, 0.0]},
                 "components": {"g": {"joints": ["a", "b"], "fixed": True}}}
        for key in ("fabrication", "drive"):
            if key in data:
                probe[key] = data[key]
        lk = from_dict(probe, source)
        fab = lk.fabrication if "fabrication" in data else fab
        drive = lk.drive if "drive" in data else drive
    if "fabrication" not in data:
        for k, design, _, _, _, leg in specs[1:]:
            if leg.fabrication != fab:
                diff = next(f for f in Fabrication.__dataclass_fields__
                            if getattr(leg.fabrication, f) != getattr(fab, f))
                err(f"module {k} ({design}): its [fabrication] {diff} = "
                    f"{getattr(leg.fabrication, diff)!r} differs from module 1's "
                    f"{getattr(fab, diff)!r}; one stack has one set of parts: give the "
                    "machine a [fabrication] table")
    if drive.motor_kind == "servo":
        what = f"the {MOTORS[drive.motor].title}" if drive.motor else "a servo"
        err(f"[drive]: {what} turns through a limited range; a machine's crankshaft "
            "turns full turns (name a continuous motor: "
            + ", ".join(f'"{k}"' for k, v in MOTORS.items() if v.kind == "continuous") + ")")
    motion = _table(err, data, "motion", MOTION_KEYS)
    samples = motion.get("samples", first.motion.samples)
    if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= 100_000:
        err(f"[motion] samples must be an integer 1..100000, got {samples!r}")
    shaft = mach.get("shaft")
    if shaft is not None and not isinstance(shaft, str):
        err(f"[machine] shaft must be a joint name, got {shaft!r}")
    given = mach.get("standoffs")
    standoffs = None
    if given is not None:
        if not isinstance(given, list) or not given or len(given) > 12:
            err("[machine] standoffs must be a list of 1 to 12 points [x, y]")
        standoffs = []
        for i, p in enumerate(given):
            if not isinstance(p, list) or len(p) != 2:
                err(f"[machine] standoffs[{i}]: expected [x, y], got {p!r}")
            standoffs.append(tuple(number(err, v, f"[machine] standoffs[{i}]") for v in p))
    pivots = mach.get("pivots", "auto")
    if pivots not in PIVOTS:
        err(f"[machine] pivots must be one of {', '.join(repr(p) for p in PIVOTS)}, got "
            f"{pivots!r}")
    side = mach.get("posts", "auto")
    if side not in POST_SIDES:
        err(f"[machine] posts must be one of {', '.join(repr(p) for p in POST_SIDES)}, got "
            f"{side!r}")

    def build(which: str) -> Machine:
        return _assemble(err, source, name, specs, fab, drive, samples, shaft, standoffs,
                         pivots, which, side != "auto", build)

    return build("below" if side == "auto" else side)


def _table(err: ErrorAt, data: Mapping, key: str, keys: set[str]) -> Mapping:
    t = data.get(key, {})
    if not isinstance(t, Mapping):
        err(f"[{key}] must be a table")
    no_unknown(err, t, keys, f"[{key}]")
    return t


# -- building the merged linkage ----------------------------------------------------------


@dataclass
class _Leg:
    """One module's legs, rebuilt at its phase: machine joint -> position, components."""

    joints: dict[str, np.ndarray]
    components: list[Component]
    fixed: dict[str, np.ndarray]  # leg fixed pivots (leg joint + side) -> position
    fixed_names: dict[str, str]  # the same -> the machine joint name of a post there
    feet: list[str]
    fasteners: dict[str, str]
    joint_map: dict[str, str]
    mirror_map: dict[str, str]


def _assemble(err: ErrorAt, source: str, name: str, specs: list, fab: Fabrication,
              drive: Drive, samples: int, shaft: str | None, standoffs,
              pivots: str = "auto", side: str = "below", side_given: bool = False,
              rebuild: Any = None) -> Machine:
    """The Machine of the parsed modules (see the module docstring)."""
    axis = None
    direction = None
    legs: list[tuple[Any, _Leg, str]] = []
    for k, design, path, phase, mirror, leg in specs:
        where = f"module {k} ({design})"
        crank, motor, o = _crank(err, where, leg, shaft)
        if axis is None:
            axis, direction, axis_where = o, motor.direction, f"module 1's '{motor.joint}'"
        elif np.linalg.norm(o - axis) > AXIS_TOL:
            err(f"{where}: its crank axis '{motor.joint}' is at ({o[0]:g}, {o[1]:g}), not on "
                f"the machine's shaft axis ({axis[0]:g}, {axis[1]:g}) ({axis_where}): the "
                "modules of a machine turn on one shaft (move the leg's joints so that its "
                "crank axis is the shaft's)")
        if motor.direction != direction:
            err(f"{where}: its motor turns {motor.direction}, module 1's {direction}: one "
                "shaft turns one way")
        legs.append((k, _rebuild(err, where, source, leg, crank, motor, phase, mirror,
                                 f"m{k}"), design))
    # fixed pivots: a through-axle (every frame carries it: two-sided) where no moving
    # part of any module passes over it, else a post in the frame below (or above) each
    # module
    n = len(specs)
    journals = tuple(f"J{k}" for k in range(n + 1))
    frames = tuple(f"frame{k}" for k in range(n + 1))
    ax = (float(axis[0]), float(axis[1]))
    axles, where_of = _pivots(legs, set())
    where_of_all = dict(where_of)
    lk = _merged(source, name, fab, drive, samples, legs, axles, where_of, {}, {}, journals,
                 frames, ax, direction)
    groups: dict[tuple, tuple[int, list[str]]] = {}
    for (k, lg, _), spec in zip(legs, specs):
        groups.setdefault((str(spec[2].resolve()), spec[4]),
                          (k, [f"m{k}_web0"] + [c.name for c in lg.components]))
    if pivots == "posts":
        posted = set(where_of)
    elif pivots == "axles":
        posted = set()
    else:
        posted = _crossed(lk, axles, where_of, groups.values(), fab)
    given = standoffs is not None
    pivot_pts = dict(axles)  # (every pivot: the positions do not depend on the mode)
    axles, where_of = _pivots(legs, posted)
    posts = {k: _post_names(k, lg, posted) for k, lg, _ in legs}
    both = _two_sided(lk, legs, specs, groups, posted, posts, where_of_all, fab) if (
        pivots == "auto") else frozenset()
    if standoffs is None:
        standoffs = place_standoffs(lk, [g[1] for g in groups.values()], journals,
                                    pivot_pts, STANDOFFS)
    stand = {f"S{i + 1}": (float(x), float(y)) for i, (x, y) in enumerate(standoffs)}
    lk = _merged(source, name, fab, drive, samples, legs, axles, where_of, posts, stand,
                 journals, frames, ax, direction, side, both)
    allposts = {p: xy for k in posts for p, xy in posts[k].items()}
    for f in frames:  # each plate's holes, the posts of both its modules among them
        held = {j: allposts[j] for j in lk.components[f].joints if j in allposts}
        _check_frame_points(err, ax, {**axles, **held}, stand, fab)
    modules = []
    for (k, lg, design), spec in zip(legs, specs):
        _, _, path, phase, mirror, leg = spec
        comps = tuple(c.name for c in lg.components)
        modules.append(Module(
            index=k, design=design, path=path, phase=phase, mirror=mirror, leg=leg,
            prefix=f"m{k}", components=(f"m{k}_web0", f"m{k}_web1") + comps,
            webs=(f"m{k}_web0", f"m{k}_web1"), frames=(frames[k - 1], frames[k]),
            journals=(journals[k - 1], journals[k]), throw=lg.joint_map["__throw__"],
            posts=tuple(posts[k]),
            feet=tuple(lg.feet),
            joints=MappingProxyType({a: b for a, b in lg.joint_map.items()
                                     if a != "__throw__"}),
            mirror_joints=MappingProxyType(dict(lg.mirror_map))))
    return Machine(name, source, tuple(modules), lk, ax, direction, frames, journals,
                   MappingProxyType(axles), MappingProxyType(stand), given,
                   posts=MappingProxyType(allposts), post_side=side,
                   post_side_given=side_given, rebuild=rebuild, two_sided=both)


def _pivots(legs: list, posted: set) -> tuple[dict, dict]:
    """(through-axle name -> position, position key -> axle name) of every fixed pivot
    not in `posted` (position keys rounded to 1e-6 mm)."""
    axles: dict[str, tuple[float, float]] = {}
    where_of: dict[tuple, str] = {}
    for _, lg, _ in legs:
        for key, p in lg.fixed.items():
            at = (round(float(p[0]), 6), round(float(p[1]), 6))
            if at in posted or at in where_of:
                continue
            base = "axle_" + key
            nm, i = base, 2
            while nm in axles:
                nm, i = f"{base}{i}", i + 1
            where_of[at] = nm
            axles[nm] = (float(p[0]), float(p[1]))
    return axles, where_of


def _post_names(k: int, lg: _Leg, posted: set) -> dict[str, tuple[float, float]]:
    """The posts of module k: its fixed pivots at `posted` positions, named like its
    joints (m<k>_B, m<k>x_B for the mirror image)."""
    out = {}
    for key, p in lg.fixed.items():
        if (round(float(p[0]), 6), round(float(p[1]), 6)) in posted:
            out[lg.fixed_names[key]] = (float(p[0]), float(p[1]))
    return out


def _two_sided(lk: Linkage, legs: list, specs: list, groups: dict, posted: set,
               posts: dict, where_of: dict, fab: Fabrication) -> frozenset[str]:
    """The posts held by both frame plates of their module: a pivot that a part of
    another module passes over (no axle through every plate) but no moving part of its
    own module does, at a point no other module has a pivot (its hole in a plate between
    two modules is its own)."""
    def key(p) -> tuple[float, float]:
        return (round(float(p[0]), 6), round(float(p[1]), 6))

    count: dict[tuple, int] = {}
    for _, lg, _ in legs:
        for at in {key(p) for p in lg.fixed.values()}:
            count[at] = count.get(at, 0) + 1
    out = set()
    for (k, lg, _), spec in zip(legs, specs):
        own = groups[(str(spec[2].resolve()), spec[4])]
        for name, xy in posts[k].items():
            at = key(xy)
            if at in posted and count[at] == 1 and not _crossed(
                    lk, {}, {at: where_of[at]}, [own], fab):
                out.add(name)
    return frozenset(out)


def _crossed(lk: Linkage, axles: dict, where_of: dict, groups, fab: Fabrication) -> set:
    """Positions of the fixed pivots that a moving part of some module not joined to
    them passes over (within the pivot's disc plus the parts' half width), over the
    cycle: they cannot be through-axles."""

    out = set()
    for at, nm in where_of.items():
        f = lk.fastener(nm) if nm in lk.pins else fastener(fab)
        rp = max(0.5 * fab.bar_width, keepout_radius(fab, f))
        for _, comps in groups:
            others = [c for c in comps if nm not in lk.components[c].joints]
            if not others:
                continue
            d = swept_clearance(lk, np.array([at]), samples=lk.motion.samples,
                                components=others)[0]
            if d < rp + 0.25:
                out.add(at)
                break
    return out


def _crank(err: ErrorAt, where: str, leg: Linkage, shaft: str | None):
    """(crank component, motor, axis position) of a leg, refused unless it is one crank
    bar on the shaft joint turned once per cycle."""
    if len(leg.motors) != 1:
        err(f"{where}: {len(leg.motors)} motors; a module is driven by the crankshaft alone "
            "(one motor on one crank bar)")
    m = leg.motors[0]
    if shaft is not None and m.joint != shaft:
        err(f"{where}: its motor is on '{m.joint}', not on the machine's shaft joint "
            f"'{shaft}' ([machine] shaft): the module's motor joint must be the crank axis")
    crank = leg.components[m.drives]
    if len(crank.joints) != 2:
        err(f"{where}: the crank '{crank.name}' has {len(crank.joints)} joints; a module's "
            "crank must be a bar from the shaft to the throw pin (the webs replace it)")
    if m.speed != 1:
        err(f"{where}: the motor turns at speed {m.speed:g}; a module on the crankshaft "
            "turns once per turn of the shaft (speed 1)")
    if leg.motion.angles is not None:
        err(f"{where}: the leg has an explicit [motion] angles profile; a module on the "
            "crankshaft turns full turns (an oscillating input cannot be on a shaft that "
            "turns)")
    for c in leg.components.values():
        if not c.fixed and c.name != crank.name and m.joint in c.joints:
            err(f"{where}: component '{c.name}' turns about the crank axis '{m.joint}'; in a "
                "module only the crank may (the webs replace it: there is no axle inside a "
                "module)")
    return crank, m, leg.initial[leg.joint_index(m.joint)].copy()


def _rebuild(err: ErrorAt, where: str, source: str, leg: Linkage, crank: Component,
             motor: Motor, phase: float, mirror: bool, prefix: str) -> _Leg:
    """The module's legs at its phase (and their mirror image), with machine names."""

    O = motor.joint
    A = next(j for j in crank.joints if j != O)
    try:
        pos = simulate(leg, angles=np.radians([phase])).positions[0]
    except LockupError as e:
        raise LockupError(f"{source}: {where}: at phase {phase:g}° {e}", sample=0,
                          angle=e.angle, joint=e.joint) from None
    base = leg.replace(initial=pos, motors=(replace(motor, phase=0.0),))
    try:
        simulate(base)  # the whole cycle at the machine's samples is checked later
    except LockupError as e:
        raise LockupError(f"{source}: {where}: {e}", sample=e.sample, angle=e.angle,
                          joint=e.joint) from None
    o = pos[leg.joint_index(O)]
    images = [("", pos)]
    if mirror:
        a0 = pos[leg.joint_index(A)] - o
        th = math.atan2(a0[1], a0[0])
        phi = motor.sign * (math.pi - 2 * th)
        P = simulate(base, angles=np.array([phi])).positions[0].copy()
        P[:, 0] = 2 * o[0] - P[:, 0]
        if np.linalg.norm(P[leg.joint_index(A)] - pos[leg.joint_index(A)]) > 1e-6:
            err(f"{where}: the mirror image's throw does not meet the leg's")  # pragma: no cover
        images.append(("x", P))
    fixed = leg.fixed_joints
    joints: dict[str, np.ndarray] = {}
    comps: list[Component] = []
    fixed_pos: dict[str, np.ndarray] = {}
    fixed_names: dict[str, str] = {}
    feet: list[str] = []
    fasteners: dict[str, str] = {}
    maps: list[dict[str, str]] = []
    throw = f"{prefix}_{A}"
    joints[throw] = pos[leg.joint_index(A)]
    for side, P in images:
        name = {A: throw, O: "__shaft__"}
        for j in leg.joint_names:
            if j in (O, A):
                continue
            if j in fixed:
                key = j + side
                fixed_pos[key] = P[leg.joint_index(j)]
                fixed_names[key] = f"{prefix}{side}_{j}"
                name[j] = "__fixed__" + key
            else:
                name[j] = f"{prefix}{side}_{j}"
                joints[name[j]] = P[leg.joint_index(j)]
        for c in leg.components.values():
            if c.fixed or c.name == crank.name:
                continue
            comps.append(Component(f"{prefix}{side}_{c.name}", tuple(name[j] for j in c.joints)))
        feet += [name[t] for t in leg.motion.trace if not name[t].startswith("__")]
        for j, kind in leg.pin_fasteners.items():
            fasteners[name[j]] = kind
        maps.append(name)
    used = {j for c in comps for j in c.joints}
    fixed_pos = {k: v for k, v in fixed_pos.items() if "__fixed__" + k in used}
    jm = dict(maps[0])
    jm["__throw__"] = throw
    return _Leg(joints, comps, fixed_pos, fixed_names, feet, fasteners, jm,
                maps[1] if mirror else {})


def _merged(source: str, name: str, fab: Fabrication, drive: Drive, samples: int,
            legs: list, axles: dict, where_of: dict, posts: dict, standoffs: dict,
            journals: tuple, frames: tuple, axis: tuple[float, float], direction: str,
            side: str = "below", both: frozenset = frozenset()) -> Linkage:
    """The Linkage of the whole machine."""
    names: list[str] = []
    init: list[tuple[float, float]] = []

    def add(n: str, p) -> None:
        names.append(n)
        init.append((float(p[0]), float(p[1])))

    for j in journals:
        add(j, axis)
    for a, p in axles.items():
        add(a, p)
    for s, p in standoffs.items():
        add(s, p)
    for group in posts.values():
        for s, p in group.items():
            add(s, p)
    comps: dict[str, Component] = {}
    for k, f in enumerate(frames):  # frame k: the top of module k, the bottom of k+1
        one = [p for p in posts.get(k + 1 if side == "below" else k, ()) if p not in both]
        two = [p for m in (k, k + 1) for p in posts.get(m, ()) if p in both]
        comps[f] = Component(f, (journals[k],) + tuple(axles) + tuple(standoffs)
                             + tuple(one) + tuple(two), True)
    motors = []
    fasteners: dict[str, str] = {}
    trace: list[str] = []
    for k, lg, _ in legs:
        for j, p in lg.joints.items():
            add(j, p)

        def real(j: str, lg=lg) -> str:
            if j.startswith("__fixed__"):
                key = j.removeprefix("__fixed__")
                p = lg.fixed[key]
                at = (round(float(p[0]), 6), round(float(p[1]), 6))
                return where_of[at] if at in where_of else lg.fixed_names[key]
            return j

        throw = lg.joint_map["__throw__"]
        w0, w1 = f"m{k}_web0", f"m{k}_web1"
        comps[w0] = Component(w0, (journals[k - 1], throw))
        comps[w1] = Component(w1, (journals[k], throw))
        for c in lg.components:
            comps[c.name] = Component(c.name, tuple(real(j) for j in c.joints))
        motors.append(Motor(journals[k - 1], w0, direction))
        for j, kind in lg.fasteners.items():
            fasteners.setdefault(real(j), kind)
        trace += lg.feet
    return Linkage(name=name, joint_names=tuple(names), initial=np.array(init),
                   components=comps, motors=tuple(motors),
                   motion=MotionSettings(samples, None, tuple(trace)), fabrication=fab,
                   source=source, pin_fasteners=fasteners, drive=drive).replace()


def _sub_linkage(machine: Machine, module: Module) -> Linkage:
    """The module between its frames, as a Linkage of its own (see `module_linkage`)."""
    lk = machine.linkage
    keep = list(module.frames) + list(module.components)
    comps = {c: lk.components[c] for c in keep}
    used = {j for c in comps.values() for j in c.joints}
    names = tuple(j for j in lk.joint_names if j in used)
    init = lk.initial[[lk.joint_index(j) for j in names]]
    motors = tuple(m for m in lk.motors if m.drives in comps)
    trace = tuple(t for t in lk.motion.trace if t in used)
    fasteners = {j: k for j, k in lk.pin_fasteners.items() if j in used}
    sub = Linkage(name=f"{machine.name}: {module.label}", joint_names=names, initial=init,
                  components=comps, motors=motors, motion=replace(lk.motion, trace=trace),
                  fabrication=lk.fabrication, source=f"{machine.source}: {module.label}",
                  pin_fasteners=fasteners, drive=lk.drive)
    return sub.replace()


# -- standoffs -----------------------------------------------------------------------------


def standoff_radius(fab: Fabrication) -> float:
    """Radius of a standoff's disc: its tube (bar_width) or its bolt's hardware."""

    return max(0.5 * fab.bar_width, keepout_radius(fab, fastener(fab)))


def motor_box(drive: Drive, axis: tuple[float, float]) -> np.ndarray | None:
    """The motor body's footprint in the plane, corners (4, 2), or None without a
    catalogue motor: its width along x and depth along y, centred between the shaft axis
    and its mounting holes (the catalogue gives the holes relative to the shaft)."""
    if not drive.motor:
        return None
    m = MOTORS[drive.motor]
    w, d, _ = m.body
    c = np.array(axis) + 0.5 * np.mean(np.array(m.mount), axis=0)
    return c + np.array([[-w, -d], [w, -d], [w, d], [-w, d]]) / 2


def swept_clearance(lk: Linkage, points: np.ndarray, samples: int = 60,
                    components=None) -> np.ndarray:
    """The least distance from each point (P, 2) to the outline of any moving component
    (or of `components`) over `samples` poses of the cycle: a coarse map for placing
    standoffs (the layering then proves the chosen ones over the continuous motion),
    shape (P,)."""

    pos = simulate(lk, samples=samples).positions  # (n, J, 2)
    r = geo.footprint_radius(lk)
    q = np.asarray(points, float)
    best = np.full(len(q), np.inf)
    names = [c for c in (components or lk.components) if not lk.components[c].fixed]
    for c in names:
        h = geo.hull_joints(lk, c)
        V = pos[:, h]  # (n, H, 2)
        lo, hi = V.min(axis=(0, 1)), V.max(axis=(0, 1))
        near = np.all((q >= lo - 30.0) & (q <= hi + 30.0), axis=1)  # farther: >= 30 mm
        d = np.full(len(q), 30.0)
        if near.any():
            A, B = V, np.roll(V, -1, axis=1)
            d[near] = geo.point_segment_distance(q[near, None, None], A[None], B[None]).min(
                axis=(1, 2))
            if len(h) >= 3:  # inside the plate's hull
                inside = geo._inside(V[None], q[near, None]).any(axis=1)
                d[near] = np.where(inside, 0.0, d[near])
        best = np.minimum(best, d - r)
    return best


def place_standoffs(lk: Linkage, modules: list[list[str]], journals: tuple,
                    axles: Mapping, count: int = STANDOFFS) -> list[tuple[float, float]]:
    """Standoff centres clear of every moving part of every module over the cycle.

    Candidates on a 2 mm grid around the frame's pivots; a candidate is free when its
    disc (`standoff_radius`) keeps STANDOFF_MARGIN from every moving outline (modules of
    one leg design and mirror sweep the same region at any phase: mapped once), from the
    journal, the axles and the motor body. The first standoff is the free candidate
    nearest the centre of the pivots; each next one maximises its distance from those
    chosen minus how far it grows the plate (its distance outside the hull of the pivots
    and the standoffs chosen): the plates are tied at their corners and stay small.

    Args:
        modules: per distinct leg geometry, its moving components.
    """
    fab = lk.fabrication
    rs = standoff_radius(fab)
    axis = lk.initial[lk.joint_index(journals[0])]
    fixed = np.array([axis] + [list(p) for p in axles.values()])
    centre = fixed.mean(axis=0)
    lo = np.floor(fixed.min(axis=0) - 70.0)
    hi = np.ceil(fixed.max(axis=0) + 70.0)
    xs, ys = np.arange(lo[0], hi[0] + 1e-9, 2.0), np.arange(lo[1], hi[1] + 1e-9, 2.0)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    need = rs + STANDOFF_MARGIN
    ok = np.ones(len(grid), bool)
    for comps in modules:
        ok &= swept_clearance(lk, grid, components=comps) >= need
    d_fixed = np.linalg.norm(grid[:, None] - fixed[None], axis=-1).min(axis=1)
    ok &= d_fixed >= 2 * rs + STANDOFF_MARGIN
    box = motor_box(lk.drive, tuple(axis))
    if box is not None:
        inside = geo._inside(box[None], grid)
        d_box = geo.point_segment_distance(grid[:, None], box[None], np.roll(box, -1, 0)[None])
        ok &= ~inside & (d_box.min(axis=1) >= rs + STANDOFF_MARGIN)
    free = grid[ok]
    if len(free) < count:
        raise DesignError(f"{lk.source}: no room for {count} standoffs: fewer than {count} "
                          "points near the frame stay clear of every moving part; give "
                          "[machine] standoffs")
    chosen = [int(np.argmin(np.linalg.norm(free - centre, axis=1)))]
    for _ in range(count - 1):
        d = np.linalg.norm(free[:, None] - free[chosen][None], axis=-1).min(axis=1)
        hull = geo.convex_hull(np.vstack([fixed, free[chosen]]))
        grow = _outside(hull, free)
        score = d - grow
        score[d < 2 * rs + STANDOFF_MARGIN] = -np.inf
        chosen.append(int(np.argmax(score)))
    return [(float(x), float(y)) for x, y in free[chosen]]


def _outside(hull: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance of points q (P, 2) outside the convex polygon `hull` (0 inside), (P,)."""
    if len(hull) < 3:
        return geo.point_segment_distance(q[:, None], hull[None], np.roll(hull, -1, 0)[None]
                                          ).min(axis=1)
    d = geo.point_segment_distance(q[:, None], hull[None], np.roll(hull, -1, 0)[None]).min(
        axis=1)
    return np.where(geo._inside(np.broadcast_to(hull, (len(q),) + hull.shape), q), 0.0, d)


def _check_frame_points(err: ErrorAt, axis, axles: Mapping, standoffs: Mapping,
                        fab: Fabrication) -> None:
    """Holes of a frame plate keep the material between them: journal, axles and
    standoffs at least a disc apart."""
    pts = {"the journal": axis, **{f"axle '{a}'": p for a, p in axles.items()},
           **{f"standoff '{s}'": p for s, p in standoffs.items()}}
    items = list(pts.items())
    need = fab.bar_width
    for i in range(len(items)):
        for j in range(i + 1, len(items)):
            d = math.dist(items[i][1], items[j][1])
            if d < need:
                err(f"frame plates: {items[i][0]} and {items[j][0]} are {d:.2f} mm apart; "
                    f"their holes need {need:g} mm (bar_width) between centres")
