"""The scene of an animation: every part's real outline (the profile the build cuts),
discretised once, its rigid frame per frame, the layer colours, the growing traces and
the readouts (motor angle, margin, feet on the ground, the lock-up). Numpy arrays only:
`present.animate` draws and writes them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from linkfab.errors import LinkfabError
from linkfab.fabrication.parts import Arc, Hole, Profile, component_profiles, hole_segments
from linkfab.kinematics.gait import gait, ground_contact
from linkfab.kinematics.motion import Motion, closing_step, simulate
from linkfab.kinematics.summary import lockup
from linkfab.layering.assign import assign_layers
from linkfab.layering.result import Layering
from linkfab.model.design import Linkage
from linkfab.model.geometry import component_frames

DEFAULT_SIZE = (640, 480)
DEFAULT_FRAMES = 360
"""Frames when none are asked for: the design's samples, at most this many."""
SUPERSAMPLE = 2

# colours (RGB): layers (10 hues, then their light tints), traces, and the rest
def _rgb(h: str) -> tuple[int, int, int]:
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


LAYER_COLOURS = tuple(_rgb(h) for h in (
    "1f77b4", "ff7f0e", "2ca02c", "d62728", "9467bd", "8c564b", "e377c2", "7f7f7f", "bcbd22",
    "17becf", "aec7e8", "ffbb78", "98df8a", "ff9896", "c5b0d5", "c49c94", "f7b6d2", "c7c7c7",
    "dbdb8d", "9edae5"))
TRACE_COLOURS = tuple(_rgb(h) for h in (
    "1b9e77", "d95f02", "7570b3", "e7298a", "66a61e", "e6ab02", "a6761d", "666666"))
BACKGROUND = (255, 255, 255)
STRIP = (240, 240, 240)
EDGE = (40, 40, 40)
PIN = (60, 60, 60)
TEXT = (0, 0, 0)
LOCK = (220, 0, 0)
GROUND = (0, 150, 0)


def hex_colour(c: tuple[int, int, int]) -> str:
    return f"#{c[0]:02x}{c[1]:02x}{c[2]:02x}"


# -- the scene -----------------------------------------------------------------------------


@dataclass(frozen=True)
class View:
    """The map from the design plane (mm, y up) to pixels (y down):
    px = ox + scale·x, py = oy − scale·y."""

    scale: float
    ox: float
    oy: float

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Pixel coordinates of points (..., 2) in mm."""
        xy = np.asarray(xy, dtype=float)
        out = np.empty_like(xy)
        out[..., 0] = self.ox + self.scale * xy[..., 0]
        out[..., 1] = self.oy - self.scale * xy[..., 1]
        return out


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything an animation draws, for every backend. N frames, C components, J joints.

    Attributes:
        linkage: the design. motion: the motion at the frame angles (the frames are its
            samples `samples`, then the lock-up frame when it locks).
        samples: the motion sample of each frame, shape (N,) (−1: the design pose x̄, shown
            when the lock-up leaves no valid sample before it).
        positions: joint positions per frame (mm), shape (N, J, 2).
        transforms: component frames per frame, shape (N, C, 2, 3) (`component_frames`).
        outlines: per component, its outline in x̄ (mm), shape (K, 2), and its holes.
        order: component indices from the lowest layer up (drawing order).
        colours: RGB per component. layers: component -> layer, or None (by component).
        note: how the parts are coloured (and why not by layer).
        view: mm -> pixels. size: (width, height) pixels. header, footer: strip heights.
        text: the readout lines of every frame. feet: walker feet (joint indices), and
        contact (N, F): which are on the ground. lock: the lock-up frame's failing joints
        and its message, or None. pin_radius: the pins' drawn radius, pin_diameter/2.
    """

    linkage: Linkage
    motion: Motion
    samples: np.ndarray
    positions: np.ndarray
    transforms: np.ndarray
    outlines: tuple[np.ndarray, ...]
    holes: tuple[tuple[np.ndarray, ...], ...]
    order: tuple[int, ...]
    colours: tuple[tuple[int, int, int], ...]
    layers: dict[str, int] | None
    note: str
    view: View
    size: tuple[int, int]
    header: int
    footer: int
    font_px: int
    text: tuple[tuple[str, ...], ...]
    traces: tuple[int, ...]
    feet: tuple[int, ...]
    contact: np.ndarray | None
    lock: tuple[tuple[str, ...], str] | None
    pin_radius: float

    @property
    def frames(self) -> int:
        return len(self.samples)

    def summary(self) -> str:
        """What `linkfab animate` prints."""
        lk = self.linkage
        lines = [f"{lk.name} ({lk.source})",
                 f"  {self.frames} frames at {self.size[0]}x{self.size[1]}; {self.note}"]
        if self.feet:
            names = ", ".join(lk.joint_names[k] for k in self.feet)
            lines.append(f"  walker: feet {names} marked green while on the ground")
        if self.lock is not None:
            lines.append(f"  the motion cycle {self.lock[1]}; the last frame marks it")
        return "\n".join(lines)


def frame_angles(lk: Linkage, frames: int) -> tuple[np.ndarray | None, int | None]:
    """(angles, samples) to simulate `frames` frames over the design's cycle: a uniform
    profile is sampled uniformly (samples=frames); an explicit profile is resampled
    linearly along its index (over the closing step too when it is a closed cycle)."""
    if lk.motion.angles is None:
        return None, frames
    phi = lk.motion.phi()
    n = len(phi)
    if frames == n:
        return phi, None
    closing = closing_step(lk, phi, False)
    if closing is not None:
        u = np.arange(frames) * (n / frames)
        return np.interp(u, np.arange(n + 1), np.append(phi, phi[-1] + closing)), None
    u = np.linspace(0.0, n - 1.0, frames)
    return np.interp(u, np.arange(n), phi), None


def scene(lk: Linkage, *, frames: int | None = None, size: tuple[int, int] = DEFAULT_SIZE,
          layering: Layering | None = None, mounts: bool = True) -> Scene:
    """The Scene of `lk`'s motion cycle in `frames` frames (default: the design's samples,
    at most DEFAULT_FRAMES) on a canvas of `size` pixels, coloured by `layering` (default:
    the design's, laid out here); `mounts`: the frames' mounting holes where the build
    places them (False for a machine, whose frame plates carry standoffs).

    Raises:
        DesignError: the profiles cannot be made (holes too close, …).
    """
    design = simulate(lk, strict=False)
    n = frames or min(design.samples, DEFAULT_FRAMES)
    angles, samples = frame_angles(lk, n)
    m = simulate(lk, samples=samples, strict=False) if angles is None else simulate(
        lk, angles=angles, strict=False)
    names = tuple(lk.components)
    layers, lay = None, None
    try:
        if not design.complete:
            raise LinkfabError("the cycle locks up")
        lay = layering if layering is not None else assign_layers(lk, design)
        layers = {c: int(lay.layer[c]) for c in names}
        note = f"coloured by layer ({lay.count} layers)"
    except LinkfabError as e:
        reason = str(e).split(": ", 1)[-1] if str(e).startswith(lk.source) else str(e)
        note = f"coloured by component: no layering ({reason[:160]})"
    if layers is not None:
        colours = tuple(LAYER_COLOURS[layers[c] % len(LAYER_COLOURS)] for c in names)
        order = tuple(sorted(range(len(names)), key=lambda k: (layers[names[k]], k)))
    else:
        colours = tuple(LAYER_COLOURS[k % len(LAYER_COLOURS)] for k in range(len(names)))
        order = tuple(range(len(names)))

    lock = lockup(lk, m)
    if lock is None:
        shown = np.arange(m.samples)
        pos = np.asarray(m.positions)
        lock_info = None
    else:
        i, last, failed = lock
        shown = np.append(np.arange(i), -1 if last is None else last)
        pos = np.concatenate([m.positions[:i], (lk.initial if last is None
                                                else m.positions[last])[None]])
        deg = math.degrees(float(m.angles[i]))
        said = (f"locks up at motor angle {deg:.2f}° (frame {i + 1} of {n}): "
                f"cannot place {', '.join(failed)}")
        lock_info = (failed, said)
    T = component_frames(lk, pos)
    profiles = component_profiles(lk, lay if mounts else None)  # the build's cut

    w, h = size
    font_px = max(10, round(min(w, 1.33 * h) / 48))
    line = round(font_px * 1.3)
    header = 3 * line + line // 2
    footer = line + line // 2
    view = _fit(lk, profiles, T, size, header, footer)
    ppmm = view.scale * SUPERSAMPLE
    outlines, holes = [], []
    for c in names:
        pr = profiles[c]
        outlines.append(_outline(pr, ppmm))
        holes.append(tuple(_hole_outline(hl, ppmm) for hl in pr.holes))

    g = gait(lk, design)
    feet: tuple[int, ...] = ()
    contact = None
    if g is not None:
        feet = tuple(lk.joint_index(f) for f in g.feet)
        contact = ground_contact(pos[:, feet, 1], g.tolerance)
        if lock is not None:
            contact[-1] = False
    text = _readouts(lk, m, shown, contact, feet, lock_info)
    traces = tuple(lk.joint_index(t) for t in lk.motion.trace)
    return Scene(lk, m, shown, pos, T, tuple(outlines), tuple(holes), order, colours, layers,
                 note, view, (w, h), header, footer, font_px, text, traces, feet, contact,
                 lock_info, 0.5 * lk.fabrication.pin_diameter)


def _fit(lk: Linkage, profiles: dict[str, Profile], T: np.ndarray, size: tuple[int, int],
         header: int, footer: int) -> View:
    """The View that fits every part at every frame into the canvas between the strips."""
    pts = [np.asarray(profiles[c].points, float) for c in lk.components]
    ci = np.concatenate([np.full(len(p), k) for k, p in enumerate(pts)])
    P = np.concatenate(pts)  # (Q, 2) hull vertices in x̄
    r = max(profiles[c].radius for c in lk.components)
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for s0 in range(0, len(T), 2048):  # blocks of frames: (b, Q, 2) at a time
        Tb = T[s0:s0 + 2048][:, ci]  # (b, Q, 2, 3)
        W = np.einsum("fqij,qj->fqi", Tb[..., :2], P) + Tb[..., 2]
        lo = np.minimum(lo, W.min(axis=(0, 1)))
        hi = np.maximum(hi, W.max(axis=(0, 1)))
    lo, hi = lo - r, hi + r
    w, h = size
    pad = max(6, round(0.03 * min(w, h)))
    vw, vh = w - 2 * pad, h - header - footer - 2 * pad
    span = np.maximum(hi - lo, 1e-9)
    s = float(min(vw / span[0], vh / span[1]))
    cx, cy = (lo + hi) / 2
    return View(s, w / 2 - s * cx, header + pad + vh / 2 + s * cy)


def _arc_points(center, radius: float, a0: float, sweep: float, ppmm: float) -> np.ndarray:
    """Points of an arc, spaced so the chord strays under a quarter pixel (4 … 96 per
    turn), shape (k, 2), both ends included."""
    rp = max(radius * ppmm, 1e-9)
    step = 2 * math.acos(max(-1.0, 1 - min(2.0, 0.25 / rp)))
    per_turn = min(96, max(4, math.ceil(2 * math.pi / step)))
    k = max(2, math.ceil(per_turn * sweep / (2 * math.pi)) + 1)
    t = a0 + np.linspace(0.0, sweep, k)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def _outline(pr: Profile, ppmm: float) -> np.ndarray:
    """A profile's outline as a polygon (K, 2) in mm, counter-clockwise."""
    out = []
    for seg in pr.segments():
        if isinstance(seg, Arc):
            out.append(_arc_points(seg.center, seg.radius, seg.a0, seg.sweep, ppmm))
    return np.concatenate(out)  # the lines join consecutive arcs' ends


def _hole_outline(hl: Hole, ppmm: float) -> np.ndarray:
    """A hole's boundary as a polygon (K, 2) in mm (a circle, or the D of a shaft)."""
    out = []
    for seg in hole_segments(hl):
        if isinstance(seg, Arc):
            pts = _arc_points(seg.center, seg.radius, seg.a0, seg.sweep, ppmm)
            out.append(pts if seg.sweep < 2 * math.pi - 1e-9 else pts[:-1])
    return np.concatenate(out)


def _readouts(lk: Linkage, m: Motion, shown: np.ndarray, contact, feet, lock_info,
              ) -> tuple[tuple[str, ...], ...]:
    """The readout lines of every frame: title and frame; motor angles and margin; the
    feet on the ground (or the lock-up)."""
    N = len(shown)
    uniform = lk.motion.angles is None
    idx = np.where(shown >= 0, shown, 0)
    phi = np.asarray(m.angles)[idx]
    motors = []
    for mo in lk.motors:
        deg = np.degrees(mo.speed * phi) + mo.phase
        motors.append((mo.joint, deg % 360.0 if uniform else deg))
    tri = m.triangle_margins if m.triangle_joints else None
    lines = []
    for f in range(N):
        first = f"{lk.name}   frame {f + 1}/{N}"
        vals: dict[str, list[str]] = {}
        for j, deg in motors:
            vals.setdefault(f"{deg[f]:.1f}°", []).append(j)
        mot = "  ".join(f"motor{'s' if len(js) > 1 else ''} {', '.join(js)}: {v}"
                        for v, js in vals.items())
        if tri is not None and shown[f] >= 0 and np.isfinite(tri[shown[f]]).any():
            row = tri[shown[f]]
            t = int(np.nanargmin(row))
            mot += f"   margin 1-|t|: {row[t]:.3f} ({m.triangle_joints[t]})"
        elif tri is None:
            mot += "   margin: no triangle can lock"
        if lock_info is not None and f == N - 1:
            third = "LOCKS UP" + lock_info[1][len("locks up"):]
        elif feet:
            down = [lk.joint_names[k] for k, c in zip(feet, contact[f]) if c]
            third = (f"feet on the ground: {', '.join(down) or 'none'} "
                     f"({len(down)} of {len(feet)})")
        else:
            third = ""
        lines.append((first, mot, third))
    return tuple(lines)


