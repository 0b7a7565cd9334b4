"""Design stage: parse and validate format-1 design files into an immutable `Linkage`.

The format is specified in README.md ("Design files"). Every refusal raises
`DesignError` with a message that starts with the file and names the culprit.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from linkfab.errors import DesignError
from linkfab.model.hardware import (
    KINDS,
    PRINTED_MIN_CLEARANCE,
    FastenerError,
    chicago_gap,
    fastener,
    keepout_layers,
)
from linkfab.model.motors import DEFAULT_SHAFT, MOTORS, Shaft
from linkfab.model.tomlio import ErrorAt, no_unknown, number, parse, read_source

FORMAT = 1
NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")

# Sane ranges: numbers outside them are refused with the key named (README "Limits").
# They keep every accepted design within what the CAD kernel, the checks and memory can
# do: a part's file name fits the file system, and no evaluation overflows.
MAX_NAME = 64  # characters of a joint or component name (it names files: parts/<name>.step)
MAX_TITLE = 200  # characters of the design's `name`
MAX_JOINTS = 200
MAX_COMPONENTS = 200
MAX_LAYER = 499  # a component's pinned `layer` (0-based): a stack of at most 500 layers
MAX_REACH = 16  # layers a pin's bolt head or nut may reach past its span (sheets much
# thinner than the hardware make stacks of hundreds of layers and spacers)
MAX_COORD = 1e5  # mm: |x|, |y| of a joint (100 m)
MAX_SAMPLES = 100_000  # samples (or angles) of a cycle
MAX_ANGLE = 1e6  # degrees in an angles profile
MAX_SPEED = 1000.0  # |speed| of a motor (turns per cycle)
FAB_RANGES = {  # key: (lowest, highest) in mm, inclusive
    "thickness": (0.1, 100.0),
    "bar_width": (0.5, 1000.0),
    "pin_diameter": (0.5, 100.0),
    "clearance": (-10.0, 10.0),
    "shaft_clearance": (-2.0, 2.0),
    "layer_gap": (0.0, 100.0),
    "kerf": (0.0, 5.0),
}

MIN_WEB = 0.5  # mm of material between two holes of a part, and between a hole and the
# outline: bar_width >= pin_diameter + clearance + 2·MIN_WEB

_TOP_KEYS = {"format", "name", "joints", "components", "motors", "motion", "fabrication",
             "pins", "drive", "tools"}
_TOOL_KEYS = {"joint", "diameter"}
TOOL_DIAMETER = (0.5, 50.0)  # mm: a tool's diameter (a pen, a marker, a laser pointer)
_PIN_KEYS = {"fastener"}
_DRIVE_KEYS = {"motor", "kind"}
DRIVE_KINDS = ("continuous", "servo")
PRESETS = {  # [fabrication] preset -> the defaults it sets (a key given in the file wins)
    "laser-wood": {"process": "laser", "clearance": 0.2, "shaft_clearance": 0.1, "kerf": 0.15},
    "laser-acrylic": {"process": "laser", "clearance": 0.15, "shaft_clearance": 0.05,
                      "kerf": 0.1},
    "fdm": {"process": "fdm", "clearance": 0.6, "shaft_clearance": 0.3, "kerf": 0.0},
}
_COMPONENT_KEYS = {"joints", "fixed", "layer"}
_MOTOR_KEYS = {"joint", "drives", "direction", "speed", "phase"}
_MOTION_KEYS = {"samples", "angles", "trace"}
PROCESSES = ("laser", "fdm")


@dataclass(frozen=True)
class Component:
    """A rigid component: a bar (2 joints) or a plate (3+ joints).

    Attributes:
        name: the component's name (its key in the file).
        joints: names of its joints, in file order.
        fixed: whether it is part of the frame (its joints never move).
        layer: the layer it is pinned to in the file, or None.
    """

    name: str
    joints: tuple[str, ...]
    fixed: bool = False
    layer: int | None = None

    @property
    def is_bar(self) -> bool:
        return len(self.joints) == 2


@dataclass(frozen=True)
class Motor:
    """A motor on joint `joint` (of a fixed component) turning component `drives`.

    The driven joints turn by sign·(speed·φ_i + phase), phase in degrees as in the file.
    """

    joint: str
    drives: str
    direction: str = "ccw"
    speed: float = 1.0
    phase: float = 0.0

    @property
    def sign(self) -> int:
        """λ: +1 for ccw, -1 for cw."""
        return 1 if self.direction == "ccw" else -1


@dataclass(frozen=True)
class MotionSettings:
    """The [motion] table: uniform `samples`, or an explicit profile `angles` (degrees)."""

    samples: int = 360
    angles: tuple[float, ...] | None = None
    trace: tuple[str, ...] = ()

    def phi(self) -> np.ndarray:
        """Motor profile φ_i in radians, shape (n,)."""
        if self.angles is not None:
            return np.radians(np.asarray(self.angles, dtype=float))
        return np.arange(self.samples) * (2.0 * np.pi / self.samples)


@dataclass(frozen=True)
class Fabrication:
    """The [fabrication] table, lengths in mm."""

    process: str = "laser"
    thickness: float = 3.0
    bar_width: float = 8.0
    pin_diameter: float = 3.0
    clearance: float = 0.2
    layer_gap: float = 0.5
    kerf: float = 0.15
    shaft_clearance: float = 0.1
    fastener: str = "auto"
    preset: str = ""

    @property
    def hole_diameter(self) -> float:
        return self.pin_diameter + self.clearance


@dataclass(frozen=True)
class Tool:
    """A tool at a trace point (`[tools.<name>]`): a pen, a marker or a laser pointer of
    `diameter` mm held in a hole of the component that carries joint `joint`; it points
    down through every layer below that component, to the paper."""

    name: str
    joint: str
    diameter: float


@dataclass(frozen=True)
class Drive:
    """The [drive] table: the catalogue motor that turns the input (`motors.MOTORS`), or
    None, and its kind ("continuous" or "servo"; None: the motor's own)."""

    motor: str | None = None
    kind: str | None = None

    @property
    def shaft(self) -> Shaft:
        """The output shaft the crank's hole fits."""
        return MOTORS[self.motor].shaft if self.motor else DEFAULT_SHAFT

    @property
    def motor_kind(self) -> str:
        """"continuous" or "servo": the named kind, else the catalogue's, else continuous."""
        if self.kind:
            return self.kind
        return MOTORS[self.motor].kind if self.motor else "continuous"


_FAB_DEFAULTS = Fabrication()


@dataclass(frozen=True, eq=False)
class Linkage:
    """An immutable planar linkage in its initial configuration.

    Attributes:
        name: free text from the file.
        joint_names: joint names, in file order; index j of `initial` is joint_names[j].
        initial: x̄, the initial joint positions, shape (J, 2), read-only.
        components: mapping component name -> Component, in file order.
        motors: the motors, in file order.
        motion: the [motion] settings with defaults filled in.
        fabrication: the [fabrication] settings with defaults filled in.
        source: the file the design was read from ("<string>" when parsed from text).
        source_sha256: the sha256 of that file's bytes as read by `load` (None otherwise).
        pin_fasteners: pin joint -> its own fastener kind, from `[pins.<joint>]` tables
            (the others use `[fabrication] fastener`).
        drive: the [drive] table (the catalogue motor, if named).
        tools: the tools at trace points ([tools.<name>] tables), in file order.
    """

    name: str
    joint_names: tuple[str, ...]
    initial: np.ndarray
    components: Mapping[str, Component]
    motors: tuple[Motor, ...]
    motion: MotionSettings = field(default_factory=MotionSettings)
    fabrication: Fabrication = field(default_factory=Fabrication)
    source: str = "<string>"
    source_sha256: str | None = None
    pin_fasteners: Mapping[str, str] = field(default_factory=dict)
    drive: Drive = field(default_factory=Drive)
    tools: tuple[Tool, ...] = ()

    def __post_init__(self) -> None:
        arr = np.array(self.initial, dtype=float, copy=True)
        arr.setflags(write=False)
        object.__setattr__(self, "initial", arr)
        object.__setattr__(self, "components", MappingProxyType(dict(self.components)))
        object.__setattr__(self, "pin_fasteners", MappingProxyType(dict(self.pin_fasteners)))
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(self.joint_names)})

    # -- queries -----------------------------------------------------------------
    def joint_index(self, name: str) -> int:
        """Index of joint `name` in `joint_names` (DesignError if unknown)."""
        try:
            return self._index[name]  # type: ignore[attr-defined]
        except KeyError:
            raise DesignError(f"{self.source}: unknown joint '{name}'") from None

    @property
    def fixed_joints(self) -> frozenset[str]:
        """Joints of fixed components."""
        return frozenset(j for c in self.components.values() if c.fixed for j in c.joints)

    @property
    def pins(self) -> tuple[str, ...]:
        """Joints shared by two or more components (real pins), in joint order."""
        count = {n: 0 for n in self.joint_names}
        for c in self.components.values():
            for j in c.joints:
                count[j] += 1
        return tuple(n for n in self.joint_names if count[n] >= 2)

    def fastener_kind(self, joint: str) -> str:
        """The fastener kind that holds pin `joint` (its own, else the design's)."""
        return self.pin_fasteners.get(joint, self.fabrication.fastener)

    def fastener(self, joint: str):
        """The `hardware.Fastener` of pin `joint`."""
        return fastener(self.fabrication, self.fastener_kind(joint))

    def components_of(self, joint: str) -> tuple[str, ...]:
        """Names of the components that contain `joint`."""
        return tuple(c.name for c in self.components.values() if joint in c.joints)

    def replace(self, **changes: Any) -> Linkage:
        """A new Linkage with some attributes changed (e.g. ``initial=``), re-validated; it
        is no longer the file it was read from, so its `source_sha256` is dropped."""
        new = replace(self, **{"source_sha256": None, **changes})
        _validate(new)
        return new

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Linkage):
            return NotImplemented
        return (
            self.name == other.name
            and self.joint_names == other.joint_names
            and self.initial.shape == other.initial.shape
            and bool(np.array_equal(self.initial, other.initial))
            and dict(self.components) == dict(other.components)
            and self.motors == other.motors
            and self.motion == other.motion
            and self.fabrication == other.fabrication
            and dict(self.pin_fasteners) == dict(other.pin_fasteners)
            and self.drive == other.drive
            and self.tools == other.tools
        )

    __hash__ = None  # type: ignore[assignment]

    # -- writing -----------------------------------------------------------------
    def to_toml(self, header: str = "") -> str:
        """The design as format-1 TOML text that `loads` back to an equal Linkage.

        Args:
            header: comment text put first (each line gets "# ").
        """
        q = json.dumps  # TOML basic strings accept JSON escapes

        def key(name: str) -> str:
            return name if NAME_RE.match(name) else q(name)

        out = [("# " + line).rstrip() for line in header.splitlines()]
        out += [f"format = {FORMAT}", f"name = {q(self.name)}", "", "[joints]"]
        for n, (x, y) in zip(self.joint_names, self.initial):
            out.append(f"{n} = [{float(x)!r}, {float(y)!r}]")
        for c in self.components.values():
            out += ["", f"[components.{key(c.name)}]"]
            out.append("joints = [" + ", ".join(q(j) for j in c.joints) + "]")
            if c.fixed:
                out.append("fixed = true")
            if c.layer is not None:
                out.append(f"layer = {c.layer}")
        for m in self.motors:
            out += ["", "[[motors]]", f"joint = {q(m.joint)}", f"drives = {q(m.drives)}"]
            out += [f"direction = {q(m.direction)}", f"speed = {float(m.speed)!r}"]
            out.append(f"phase = {float(m.phase)!r}")
        out += ["", "[motion]"]
        if self.motion.angles is not None:
            out.append("angles = [" + ", ".join(repr(float(a)) for a in self.motion.angles) + "]")
        else:
            out.append(f"samples = {self.motion.samples}")
        out.append("trace = [" + ", ".join(q(t) for t in self.motion.trace) + "]")
        out += ["", "[fabrication]"]
        for f in fields(Fabrication):
            v = getattr(self.fabrication, f.name)
            if f.name == "preset" and not v:
                continue  # (its defaults are written out as the keys above)
            out.append(f"{f.name} = {q(v) if isinstance(v, str) else repr(float(v))}")
        for j, kind in self.pin_fasteners.items():
            out += ["", f"[pins.{key(j)}]", f"fastener = {q(kind)}"]
        for t in self.tools:
            out += ["", f"[tools.{key(t.name)}]", f"joint = {q(t.joint)}",
                    f"diameter = {float(t.diameter)!r}"]
        if self.drive != Drive():
            out += ["", "[drive]"]
            out += [f"motor = {q(self.drive.motor)}"] if self.drive.motor else []
            out += [f"kind = {q(self.drive.kind)}"] if self.drive.kind else []
        return "\n".join(out) + "\n"

    def save(self, path: str | Path) -> None:
        """Write `to_toml()` to `path` atomically."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_toml(), encoding="utf-8")
        tmp.replace(path)


# -- reading ---------------------------------------------------------------------


def load(path: str | Path) -> Linkage:
    """Read and validate a format-1 design file.

    Args:
        path: the .toml file.
    Returns:
        The Linkage, with defaults filled in.
    Raises:
        DesignError: naming the file and the culprit (joint, component, key, TOML line).
    """
    text, digest = read_source(path, "design", DesignError)
    return replace(loads(text, source=str(path)), source_sha256=digest)


def loads(text: str, source: str = "<string>") -> Linkage:
    """Parse design TOML `text`; `source` names it in error messages."""
    return from_dict(parse(text, source, DesignError), source=source)


def from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Linkage:
    """Build a Linkage from the parsed TOML structure (as `tomllib` returns it)."""
    err = ErrorAt(source)
    if not isinstance(data, Mapping):
        err("the design must be a TOML table")
    no_unknown(err, data, _TOP_KEYS, "top level")
    if "format" not in data:
        err("missing required key 'format' (expected format = 1)")
    fmt = data["format"]
    if isinstance(fmt, bool) or not isinstance(fmt, int) or fmt != FORMAT:
        err(f"unsupported format {fmt!r}: this linkfab reads format = {FORMAT}")
    if "name" not in data:
        err("missing required key 'name'")
    if not isinstance(data["name"], str):
        err("'name' must be a string")
    if len(data["name"]) > MAX_TITLE:
        err(f"'name' has {len(data['name'])} characters; at most {MAX_TITLE} are allowed")

    joints = data.get("joints")
    if not isinstance(joints, Mapping) or not joints:
        err("missing or empty [joints] table")
    names: list[str] = []
    coords: list[tuple[float, float]] = []
    if len(joints) > MAX_JOINTS:
        err(f"[joints] lists {len(joints)} joints; at most {MAX_JOINTS} are allowed")
    for n, v in joints.items():
        _check_name(err, n, "joint")
        if isinstance(v, Mapping) or not isinstance(v, list) or len(v) != 2:
            err(f"joint '{n}': expected coordinates [x, y], got {_short(v)}")
        xy = tuple(number(err, c, f"joint '{n}' coordinate") for c in v)
        if max(abs(c) for c in xy) > MAX_COORD:
            err(f"joint '{n}': coordinates {list(xy)} are outside ±{MAX_COORD:g} mm")
        names.append(n)
        coords.append(xy)  # type: ignore[arg-type]

    comps_raw = data.get("components")
    if not isinstance(comps_raw, Mapping) or not comps_raw:
        err("missing or empty [components] table")
    components: dict[str, Component] = {}
    if len(comps_raw) > MAX_COMPONENTS:
        err(f"[components] lists {len(comps_raw)} components; at most {MAX_COMPONENTS} are "
            "allowed")
    for cname, c in comps_raw.items():
        _check_name(err, cname, "component")
        if not isinstance(c, Mapping):
            err(f"component '{cname}': expected a table [components.{cname}]")
        no_unknown(err, c, _COMPONENT_KEYS, f"component '{cname}'")
        js = c.get("joints")
        if not isinstance(js, list) or not all(isinstance(j, str) for j in js):
            err(f"component '{cname}': 'joints' must be a list of joint names")
        fixed = c.get("fixed", False)
        if not isinstance(fixed, bool):
            err(f"component '{cname}': 'fixed' must be true or false")
        layer = c.get("layer")
        if layer is not None and (isinstance(layer, bool) or not isinstance(layer, int) or layer < 0):
            err(f"component '{cname}': 'layer' must be an integer >= 0, got {_short(layer)}")
        if layer is not None and layer > MAX_LAYER:
            err(f"component '{cname}': layer = {_short(layer)} is above the highest layer "
                f"{MAX_LAYER} (layers are counted from 0)")
        components[cname] = Component(cname, tuple(js), fixed, layer)

    motors_raw = data.get("motors", [])
    if not isinstance(motors_raw, list):
        err("'motors' must be an array of tables [[motors]]")
    motors = []
    for i, m in enumerate(motors_raw):
        where = f"motor #{i + 1}"
        if not isinstance(m, Mapping):
            err(f"{where}: expected a table [[motors]]")
        no_unknown(err, m, _MOTOR_KEYS, where)
        for key in ("joint", "drives"):
            if not isinstance(m.get(key), str):
                err(f"{where}: missing or non-string '{key}'")
        direction = m.get("direction", "ccw")
        if direction not in ("ccw", "cw"):
            err(f"{where}: direction must be \"ccw\" or \"cw\", got {direction!r}")
        speed = number(err, m.get("speed", 1.0), f"{where} speed")
        if abs(speed) > MAX_SPEED:
            err(f"{where}: speed {speed:g} is outside ±{MAX_SPEED:g} turns per cycle")
        phase = number(err, m.get("phase", 0.0), f"{where} phase")
        motors.append(Motor(m["joint"], m["drives"], direction, speed, phase))

    motion = _motion(err, data.get("motion", {}))
    fab = _fabrication(err, data.get("fabrication", {}))
    pin_fasteners = _pins(err, data.get("pins", {}))
    drive = _drive(err, data.get("drive", {}))
    tools = _tools(err, data.get("tools", {}))
    trace = motion.trace if "trace" in data.get("motion", {}) else _default_trace(names, components)
    linkage = Linkage(
        name=data["name"],
        joint_names=tuple(names),
        initial=np.array(coords, dtype=float).reshape(-1, 2),
        components=components,
        motors=tuple(motors),
        motion=replace(motion, trace=trace),
        fabrication=fab,
        source=source,
        pin_fasteners=pin_fasteners,
        drive=drive,
        tools=tools,
    )
    _validate(linkage)
    return linkage


def whole_turns(speed: float) -> bool:
    """Whether a motor of this speed turns a whole, non-zero number of times per uniform
    cycle."""
    return round(speed) != 0 and abs(speed - round(speed)) <= 1e-9


def _check_name(err: ErrorAt, name: str, what: str) -> None:
    """Joint names: letters, digits, '_' and '-'. Component names: any text that is not
    blank (they are sanitised into file names). Both at most MAX_NAME characters."""
    if len(name) > MAX_NAME:
        err(f"{what} '{name[:20]}…': the name has {len(name)} characters; at most "
            f"{MAX_NAME} are allowed (it names files)")
    if what == "component":
        if not name.strip() or not name.isprintable():
            err(f"component {name!r}: a component name must be printable and not blank")
    elif not NAME_RE.match(name):
        err(f"{what} '{name}': names may contain only letters, digits, '_' and '-'")


def _short(v: Any) -> str:
    """repr of a value from a file, cut to 60 characters (a value may be huge)."""
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _default_trace(names: list[str], components: Mapping[str, Component]) -> tuple[str, ...]:
    """Joints on one moving component only (coupler/trace points), in joint order."""
    count = {n: 0 for n in names}
    moving = {n: False for n in names}
    for c in components.values():
        for j in c.joints:
            if j in count:
                count[j] += 1
                moving[j] |= not c.fixed
    return tuple(n for n in names if count[n] == 1 and moving[n])


def _motion(err: ErrorAt, m: Any) -> MotionSettings:
    if not isinstance(m, Mapping):
        err("[motion] must be a table")
    no_unknown(err, m, _MOTION_KEYS, "[motion]")
    angles = None
    if "angles" in m:
        a = m["angles"]
        if not isinstance(a, list) or not a:
            err("[motion] 'angles' must be a non-empty list of angles in degrees")
        if len(a) < 2:
            err("[motion] 'angles' lists one angle: a motion profile needs at least 2 (the "
                "motor must move); for a uniform cycle give samples instead")
        if len(a) > MAX_SAMPLES:
            err(f"[motion] 'angles' lists {len(a)} angles; at most {MAX_SAMPLES} are allowed")
        angles = tuple(number(err, v, f"[motion] angles[{i}]") for i, v in enumerate(a))
        big = next((i for i, v in enumerate(angles) if abs(v) > MAX_ANGLE), None)
        if big is not None:
            err(f"[motion] angles[{big}] = {angles[big]:g} is outside ±{MAX_ANGLE:g} degrees")
    samples = m.get("samples", len(angles) if angles is not None else 360)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        err(f"[motion] 'samples' must be a positive integer, got {_short(samples)}")
    if samples > MAX_SAMPLES:
        err(f"[motion] samples = {samples}: at most {MAX_SAMPLES} are allowed")
    if angles is not None and samples != len(angles):
        err(f"[motion] samples = {samples} but 'angles' lists {len(angles)} angles")
    trace = m.get("trace", [])
    if not isinstance(trace, list) or not all(isinstance(t, str) for t in trace):
        err("[motion] 'trace' must be a list of joint names")
    return MotionSettings(samples, angles, tuple(trace))


def _fabrication(err: ErrorAt, f: Any) -> Fabrication:
    if not isinstance(f, Mapping):
        err("[fabrication] must be a table")
    keys = {x.name for x in fields(Fabrication)}
    no_unknown(err, f, keys, "[fabrication]")
    values: dict[str, Any] = {}
    preset = f.get("preset", "")
    if preset:
        if preset not in PRESETS:
            err(f"[fabrication] preset must be one of {_choices(PRESETS)}, got {_short(preset)}")
        values.update(PRESETS[preset])
    for k, v in f.items():
        if k == "process":
            if v not in PROCESSES:
                err(f"[fabrication] process must be \"laser\" or \"fdm\", got {v!r}")
            values[k] = v
        elif k == "fastener":
            if v not in KINDS:
                err(f"[fabrication] fastener must be one of {_choices(KINDS)}, got {_short(v)}")
            values[k] = v
        elif k == "preset":
            values[k] = v
        else:
            values[k] = number(err, v, f"[fabrication] {k}")
            lo, hi = FAB_RANGES[k]
            if not lo <= values[k] <= hi:
                err(f"[fabrication] {k} = {values[k]:g} is outside the range {lo:g}..{hi:g} mm")
    if values.get("fastener") == "chicago" and "layer_gap" not in f:
        # the heads sit in the gap between layers, not in the next layer (README)
        gap = chicago_gap(values.get("pin_diameter", Fabrication.pin_diameter))
        if gap is not None:
            values["layer_gap"] = max(Fabrication.layer_gap, gap)
    fab = Fabrication(**values)
    for k in ("thickness", "bar_width", "pin_diameter"):
        if getattr(fab, k) <= 0:
            err(f"[fabrication] {k} must be > 0, got {getattr(fab, k)}")
    for k in ("layer_gap", "kerf"):
        if getattr(fab, k) < 0:
            err(f"[fabrication] {k} must be >= 0, got {getattr(fab, k)}")
    if fab.hole_diameter <= 0:
        err(f"[fabrication] pin_diameter + clearance must be > 0, got {fab.hole_diameter}")
    if fab.bar_width <= fab.hole_diameter:
        err(
            f"[fabrication] bar_width {fab.bar_width} leaves no material around holes of "
            f"{fab.hole_diameter} (pin_diameter + clearance)"
        )
    if fab.bar_width - fab.hole_diameter < 2 * MIN_WEB:
        err(
            f"[fabrication] bar_width {fab.bar_width:g} leaves "
            f"{(fab.bar_width - fab.hole_diameter) / 2:.3g} mm of material around holes of "
            f"{fab.hole_diameter:g} mm (pin_diameter + clearance); at least {MIN_WEB:g} mm is "
            f"needed: bar_width >= {fab.hole_diameter + 2 * MIN_WEB:g}"
        )
    return fab


def shaft_hole(lk: Linkage) -> tuple[float, float | None]:
    """(diameter, distance of the flat from the centre or None) of the crank's hole for
    the motor shaft: the shaft's profile grown by `shaft_clearance`."""
    sh, c = lk.drive.shaft, lk.fabrication.shaft_clearance
    off = sh.flat_offset
    return sh.diameter + c, None if off is None else off + c / 2


def _choices(names) -> str:
    return ", ".join(f'"{n}"' for n in names)


def _pins(err: ErrorAt, p: Any) -> dict[str, str]:
    """The [pins.<joint>] tables: joint -> its own fastener kind."""
    if not isinstance(p, Mapping):
        err("[pins] must be a table of [pins.<joint>] tables")
    out = {}
    for j, t in p.items():
        if not isinstance(t, Mapping):
            err(f"pin '{j}': expected a table [pins.{j}]")
        no_unknown(err, t, _PIN_KEYS, f"pin '{j}'")
        kind = t.get("fastener")
        if kind not in KINDS:
            err(f"pin '{j}': fastener must be one of {_choices(KINDS)}, got {_short(kind)}")
        out[j] = kind
    return out


def _drive(err: ErrorAt, d: Any) -> Drive:
    """The [drive] table: a catalogue motor and its kind."""
    if not isinstance(d, Mapping):
        err("[drive] must be a table")
    no_unknown(err, d, _DRIVE_KEYS, "[drive]")
    motor, kind = d.get("motor"), d.get("kind")
    if motor is not None and motor not in MOTORS:
        err(f"[drive] motor must be one of {_choices(MOTORS)}, got {_short(motor)}")
    if kind is not None and kind not in DRIVE_KINDS:
        err(f"[drive] kind must be one of {_choices(DRIVE_KINDS)}, got {_short(kind)}")
    return Drive(motor, kind)


def _tools(err: ErrorAt, t: Any) -> tuple[Tool, ...]:
    """The [tools.<name>] tables."""
    if not isinstance(t, Mapping):
        err("[tools] must be a table of [tools.<name>] tables")
    out = []
    for name, v in t.items():
        _check_name(err, name, "tool")
        if not isinstance(v, Mapping):
            err(f"tool '{name}': expected a table [tools.{name}]")
        no_unknown(err, v, _TOOL_KEYS, f"tool '{name}'")
        if not isinstance(v.get("joint"), str):
            err(f"tool '{name}': missing or non-string 'joint' (the trace point it sits on)")
        d = number(err, v.get("diameter"), f"tool '{name}' diameter")
        lo, hi = TOOL_DIAMETER
        if not lo <= d <= hi:
            err(f"tool '{name}': diameter = {d:g} is outside the range {lo:g}..{hi:g} mm")
        out.append(Tool(name, v["joint"], d))
    return tuple(out)


def _check_tools(lk: Linkage, err: ErrorAt) -> None:
    """A tool sits on a moving trace point of one component, one tool to a joint, and
    its hole keeps the rim of the part's pin holes from the part's other holes."""
    seen: dict[str, str] = {}
    for t in lk.tools:
        where = f"tool '{t.name}'"
        if t.joint not in lk.joint_names:
            err(f"{where}: undefined joint '{t.joint}'")
        comps = lk.components_of(t.joint)
        if len(comps) != 1:
            err(f"{where}: joint '{t.joint}' is a pin (it joins {', '.join(comps)}); a tool "
                "sits on a trace point of one component")
        if lk.components[comps[0]].fixed:
            err(f"{where}: joint '{t.joint}' is on the fixed component '{comps[0]}': it would "
                "draw a dot")
        if t.joint in seen:
            err(f"{where}: joint '{t.joint}' already holds tool '{seen[t.joint]}'")
        seen[t.joint] = t.name
        hole = t.diameter + lk.fabrication.clearance
        p = lk.initial[lk.joint_index(t.joint)]
        for j in lk.components[comps[0]].joints:
            if j == t.joint or j not in lk.pins:
                continue
            gap = float(np.linalg.norm(lk.initial[lk.joint_index(j)] - p)) - (
                hole + lk.fabrication.hole_diameter) / 2
            if gap < 2 * MIN_WEB:
                err(f"{where}: its hole of {hole:g} mm at joint '{t.joint}' comes within "
                    f"{max(gap, 0):.2f} mm of the hole at joint '{j}' of part '{comps[0]}'; "
                    f"at least {2 * MIN_WEB:g} mm of material must stay between them (a "
                    "smaller tool, or the point further from the pin)")


def _check_fasteners(lk: Linkage, err: ErrorAt) -> None:
    """Every pin's fastener exists at the pin diameter, fits the process, and does not
    reach absurdly many layers past its span."""
    fab = lk.fabrication
    pins = set(lk.pins)
    for j in lk.pin_fasteners:
        if j not in pins:
            what = "an undefined joint" if j not in lk.joint_names else "a joint of one component"
            err(f"[pins.{j}]: '{j}' is {what}, not a pin (a pin joins 2 or more components)")
    shafts = {m.joint for m in lk.motors}
    for j in lk.pins:
        if j in shafts:
            continue
        where = f"pin '{j}'" if j in lk.pin_fasteners else f"pin '{j}' ([fabrication] fastener)"
        try:
            f = lk.fastener(j)
        except FastenerError as e:
            err(f"{where}: {e}")
        if f.kind == "printed" and fab.clearance < PRINTED_MIN_CLEARANCE - 1e-9:
            err(f"{where}: a printed pin needs a clearance of at least "
                f"{PRINTED_MIN_CLEARANCE:g} mm (hole − pin), got {fab.clearance:g}: with less "
                "the pin prints fused to its hole")
        reach = keepout_layers(fab, f)
        if max(reach) > MAX_REACH:
            side, mm = ("nut", f.below) if reach[0] >= reach[1] else ("head", f.above)
            err(f"{where}: thickness {fab.thickness:g} + layer_gap {fab.layer_gap:g} mm per "
                f"layer: the {f.size} {f.kind} {side} side ({mm:g} mm) reaches {max(reach)} "
                f"layers past the pin's span; at most {MAX_REACH} are allowed (thicker parts "
                "or a larger layer_gap)")


def _validate(lk: Linkage) -> None:
    """Structural checks that need the whole design (shared by load and replace)."""
    err = ErrorAt(lk.source)
    if lk.initial.shape != (len(lk.joint_names), 2) or not np.all(np.isfinite(lk.initial)):
        err("joint coordinates must be finite numbers [x, y]")
    known = set(lk.joint_names)
    used: set[str] = set()
    for c in lk.components.values():
        if len(c.joints) < 2:
            err(f"component '{c.name}' has {len(c.joints)} joint(s); a component needs 2 or more")
        seen: set[str] = set()
        for j in c.joints:
            if j not in known:
                err(f"component '{c.name}' names undefined joint '{j}'")
            if j in seen:
                err(f"component '{c.name}' lists joint '{j}' twice (duplicate name)")
            seen.add(j)
        used |= seen
        idx = [lk.joint_index(j) for j in c.joints]
        pts = lk.initial[idx]
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        scale = max(1.0, float(np.abs(pts).max()))
        close = np.argwhere(np.triu(d <= 1e-9 * scale, 1))
        if len(close):
            a, b = close[0]
            err(f"component '{c.name}': joints '{c.joints[a]}' and '{c.joints[b]}' coincide")
    clash = [c for c in lk.components if c in known]
    if clash:
        err(f"duplicate name '{clash[0]}': used for a joint and for a component")
    unused = [n for n in lk.joint_names if n not in used]
    if unused:
        err("joint(s) in no component: " + ", ".join(f"'{n}'" for n in unused))
    if not any(c.fixed for c in lk.components.values()):
        err("no fixed component: mark the frame with fixed = true")
    fixed = lk.fixed_joints
    driven: set[str] = set()
    for i, m in enumerate(lk.motors):
        where = f"motor #{i + 1} on '{m.joint}'"
        if m.joint not in known:
            err(f"{where}: undefined joint '{m.joint}'")
        if m.joint not in fixed:
            err(f"{where}: joint '{m.joint}' is not on a fixed component")
        if m.drives not in lk.components:
            err(f"{where}: drives undefined component '{m.drives}'")
        comp = lk.components[m.drives]
        if comp.fixed:
            err(f"{where}: drives fixed component '{m.drives}'")
        if m.joint not in comp.joints:
            err(f"{where}: component '{m.drives}' does not contain the motor joint '{m.joint}'")
        if m.drives in driven:
            err(f"{where}: component '{m.drives}' is driven by two motors (duplicate)")
        driven.add(m.drives)
        if m.speed == 0:
            err(f"{where}: speed must be non-zero")
        if lk.motion.angles is None and not whole_turns(m.speed):
            err(f"{where}: speed {m.speed:g} does not make a whole number of turns per cycle "
                "of the uniform profile, so the last sample does not lead back to the first; "
                "use an integer speed or an explicit [motion] angles profile")
    fab = lk.fabrication
    if fab.process == "laser":  # the cut holes are drawn kerf/2 smaller: they must stay open
        shaft = lk.drive.shaft
        rooms = [(fab.hole_diameter, f"the holes of {fab.hole_diameter:g} mm")]
        if lk.motors:
            flat = shaft_hole(lk)[1]
            rooms.append((2 * flat, f"the flat of the motor-shaft hole ({flat:g} mm from its "
                          f"centre, {shaft.text})") if flat is not None else
                         (shaft_hole(lk)[0], f"the motor-shaft hole of {shaft_hole(lk)[0]:g} mm"))
        room, what = min(rooms)
        if fab.kerf >= room:
            err(f"[fabrication] kerf = {fab.kerf:g} closes {what}: the kerf must be less than "
                f"{room:g} mm")
    if lk.motors and shaft_hole(lk)[0] <= 0:
        err(f"[fabrication] shaft_clearance = {fab.shaft_clearance:g} closes the motor-shaft "
            f"hole ({lk.drive.shaft.text})")
    _check_fasteners(lk, err)
    _check_tools(lk, err)
    seen_t: set[str] = set()
    for t in lk.motion.trace:
        if t not in known:
            err(f"[motion] trace names undefined joint '{t}'")
        if t in seen_t:
            err(f"[motion] trace lists joint '{t}' twice (duplicate name)")
        seen_t.add(t)
