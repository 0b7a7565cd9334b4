"""Hardware at the pins: the maker's choice of fastener, its real dimensions, the room it
takes beyond the stack of parts it joins, and what to buy.

Every pin is held by one fastener *kind* (`KINDS`): the design's `[fabrication] fastener`
or a pin's own `[pins.<joint>] fastener`. A kind reaches `above` mm over a pin's highest
layer (the head side) and `below` mm under its lowest (the nut, clip, flange or tail
side), within a disc of `radius`. Both reach into the layers next to the stack, so the
layering keeps every part that comes near the disc (`keepout_radius`) out of the layers
they reach (`keepout_layers`). The 3D check gets the two ends as solids (`Fastener.ends`)
and the BOM the line of what to buy with its length (`Fastener.bom`).

Dimensions are the standards' nominal values (ISO 7380, ISO 7380-2, DIN 985, DIN 934,
DIN 439, DIN 125, DIN 6799, ISO 7379, DIN 7340) and, for Chicago screws and small
shoulder screws that no standard covers, typical catalogue values. Pure data and
arithmetic: no CAD imports (the layering uses it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # (design validates against this catalogue)
    from linkfab.model.design import Fabrication

KINDS = ("auto", "locknut", "low-profile", "chicago", "shoulder", "rivet", "rod-clip",
         "printed")
"""The fastener kinds a design may name; "auto" picks one per pin diameter (`resolve`)."""

PRINTED_MIN_CLEARANCE = 0.4  # mm (hole − pin, 0.2 a side): below it printed pins fuse
PRINTED_MIN_GAP = 0.3  # mm: the layer gap of print-in-place, between stacked parts and
# under a printed pin's cap (at least one 0.2 mm print layer, with room to sag)
AXIAL_PLAY = 0.2  # mm a pivot's post, shoulder or rod is longer than the stack it carries


@dataclass(frozen=True)
class End:
    """One end of a fastener as a solid for the 3D check: `height` mm beyond the stack,
    a cylinder of `diameter` (a hex nut's across corners)."""

    name: str  # "head" (above the stack) or "nut" (below: nut, clip, flange, tail)
    height: float
    diameter: float


@dataclass(frozen=True)
class Fastener:
    """The fastener of one pin, all in mm.

    Attributes:
        kind: one of KINDS but "auto".
        size: its size, e.g. "M3", "Ø5 post (M4)", "Ø3.175 rod".
        diameter: the diameter that bears in the holes (the design's pin diameter).
        above, below: how far it reaches above and below the stack, at most (a printed
            pin's cap stands a layer gap off the stack: above = layer_gap + cap).
        radius: radius of the disc that holds all of it.
        designation: the standards it is made of, in words.
        bought: whether it is bought hardware (not printed with the parts).
        head, nut: the two ends (`End`), for the 3D check; `nut` is the lower one.
    """

    kind: str
    size: str
    diameter: float
    above: float
    below: float
    radius: float
    designation: str
    bought: bool
    head: End
    nut: End
    _bom: Callable[[Fastener, float], tuple[str, tuple[tuple[str, int], ...], float]]

    def bom(self, stack: float) -> tuple[str, tuple[tuple[str, int], ...]]:
        """(description, ((item to buy, quantity), ...)) for a pin through `stack` mm of
        parts, with the standard length to buy."""
        text, items, _ = self._bom(self, stack)
        return text, items

    def reach_below(self, stack: float) -> float:
        """How far it actually reaches below a stack of `stack` mm (a bolt's end is as
        long as bought or cut), for the 3D check."""
        return self._bom(self, stack)[2]


# -- catalogues (mm) ---------------------------------------------------------------------

# d -> (ISO 7380 head dk, k; DIN 125 washer OD, t; nut m, e, name)
_BOLT = {
    2.0: (3.5, 1.3, 5.0, 0.3, 1.6, 4.32, "hex nut DIN 934"),
    2.5: (4.7, 1.5, 6.0, 0.5, 2.0, 5.45, "hex nut DIN 934"),
    3.0: (5.7, 1.65, 7.0, 0.5, 4.0, 6.01, "locknut DIN 985"),
    4.0: (7.6, 2.2, 9.0, 0.8, 5.0, 7.66, "locknut DIN 985"),
    5.0: (9.5, 2.75, 10.0, 1.0, 5.0, 8.79, "locknut DIN 985"),
    6.0: (10.5, 3.3, 12.0, 1.6, 6.0, 11.05, "locknut DIN 985"),
    8.0: (14.0, 4.4, 16.0, 1.6, 8.0, 14.38, "locknut DIN 985"),
}
# d -> (ISO 7380-2 flanged button head dc, k; DIN 439 thin nut m, e)
_LOW = {
    3.0: (6.9, 1.65, 1.8, 6.01),
    4.0: (9.4, 2.2, 2.2, 7.66),
    5.0: (11.8, 2.75, 2.7, 8.79),
    6.0: (13.6, 3.3, 3.2, 11.05),
    8.0: (17.8, 4.4, 4.0, 14.38),
}
# post (barrel) d -> (screw thread, head diameter, head height of post flange and screw)
_CHICAGO = {4.0: ("M3", 8.0, 1.2), 5.0: ("M4", 10.0, 1.5), 6.0: ("M5", 12.0, 2.0)}
HEAD_GAP = 0.3  # mm: running clearance over a Chicago screw's head in the layer gap


def chicago_gap(d: float) -> float | None:
    """The layer gap that holds Chicago screw heads of post Ø d (head + HEAD_GAP): the
    default gap of a design whose fastener is "chicago", so that a head never reaches
    into the next layer (None: no post of that size; the fastener check refuses it)."""
    row = _CHICAGO.get(round(float(d), 3))
    return None if row is None else row[2] + HEAD_GAP


CHICAGO_LENGTHS = (3, 4, 5, 6, 8, 10, 12, 15, 18, 20, 25, 30, 35, 40, 45, 50, 60, 70, 80,
                   90, 100)
# shoulder d -> (thread, head dk, k, thread length l2, nut: DIN 985 m, e)
_SHOULDER = {
    4.0: ("M3", 7.0, 3.0, 5.0, 4.0, 6.01),
    5.0: ("M4", 8.5, 3.5, 6.5, 5.0, 7.66),
    6.0: ("M5", 10.0, 4.5, 9.5, 5.0, 8.79),
    8.0: ("M6", 13.0, 5.5, 11.0, 6.0, 11.05),
    10.0: ("M8", 16.0, 7.0, 13.0, 8.0, 14.38),
}
SHOULDER_LENGTHS = (4, 5, 6, 8, 10, 12, 16, 20, 25, 30, 35, 40, 45, 50, 60, 70, 80)
# tubular rivet d -> (head diameter, head height; DIN 125 washer OD, t)
_RIVET = {3.0: (6.0, 0.8, 7.0, 0.5), 4.0: (8.0, 1.0, 9.0, 0.8), 5.0: (10.0, 1.2, 10.0, 1.0),
          6.0: (12.0, 1.5, 12.0, 1.6)}
RIVET_LENGTHS = (4, 5, 6, 7, 8, 10, 12, 14, 16, 18, 20, 25, 30, 35, 40)
# DIN 6799 e-clips: (shaft from, shaft to) -> (groove d2, clip thickness s, outer d3,
# groove width m)
_ECLIP = (
    ((1.4, 2.0), (1.2, 0.3, 3.0, 0.34)),
    ((2.0, 2.5), (1.5, 0.4, 4.0, 0.44)),
    ((2.5, 3.0), (1.9, 0.5, 4.5, 0.54)),
    ((3.0, 4.0), (2.3, 0.6, 6.0, 0.64)),
    ((4.0, 5.0), (3.2, 0.6, 7.0, 0.64)),
    ((5.0, 7.0), (4.0, 0.7, 9.0, 0.74)),
    ((7.0, 9.0), (6.0, 0.7, 12.0, 0.74)),
    ((9.0, 12.0), (8.0, 1.0, 16.0, 1.05)),
    ((11.0, 15.0), (10.0, 1.2, 20.0, 1.25)),
    ((13.0, 18.0), (12.0, 1.3, 23.0, 1.35)),
    ((16.0, 24.0), (15.0, 1.5, 29.0, 1.55)),
    ((20.0, 31.0), (19.0, 1.75, 37.0, 1.8)),
)
CLIP_LAND = 0.6  # mm of rod beyond a clip's groove
PRINTED_CAP = 1.2  # mm: the cap of a printed pin (3 layers of 0.4), its diameter d + 2·1.5
PRINTED_CAP_RIM = 1.5  # mm: the cap's rim beyond the pin, a side

BOLT_LENGTHS = (4, 5, 6, 8, 10, 12, 14, 16, 18, 20, 22, 25, 30, 35, 40, 45, 50, 55, 60,
                65, 70, 75, 80, 90, 100, 110, 120, 130, 140, 150)  # ISO 4762 / ISO 7380


def _standard(lengths: tuple[int, ...], need: float) -> float:
    """The shortest standard length >= need (else `need` rounded up to a mm)."""
    return next((float(L) for L in lengths if L >= need - 1e-9), float(math.ceil(need)))


class FastenerError(ValueError):
    """A fastener kind that does not exist at a pin diameter (the design names the pin)."""


# -- the kinds ---------------------------------------------------------------------------


def resolve(kind: str, d: float, process: str = "laser") -> str:
    """The kind "auto" stands for at pin diameter `d`: a locknut where the metric size has
    one (M3 and up), a bolt with a hex nut for M2 and M2.5 (kept as "locknut"'s cousin:
    the same ISO 7380 bolt), a rod with e-clips for any other diameter."""
    if kind != "auto":
        return kind
    return "locknut" if round(d, 3) in _BOLT else "rod-clip"


def fastener(fab: Fabrication, kind: str | None = None, d: float | None = None) -> Fastener:
    """The fastener of kind `kind` (default the design's) for a pin of diameter `d`
    (default the design's pin diameter). Raises FastenerError when the kind does not
    exist at that diameter, naming the sizes it does come in."""
    kind = kind or fab.fastener
    d = fab.pin_diameter if d is None else d
    key = round(d, 3)
    k = resolve(kind, d, fab.process)
    make = _MAKERS.get(k)
    if make is None:
        raise FastenerError(f"unknown fastener kind {kind!r}; the kinds are "
                            + ", ".join(f'"{x}"' for x in KINDS))
    table = _TABLES[k]
    if table is not None and key not in table:
        sizes = ", ".join(f"{s:g}" for s in table)
        raise FastenerError(f'fastener "{k}" does not exist for a pin of {d:g} mm; it comes '
                            f"in pin diameters {sizes} mm")
    if k == "locknut" and kind == "locknut" and "985" not in _BOLT[key][6]:
        raise FastenerError(f'fastener "locknut" (DIN 985) does not exist for M{d:g}; it comes '
                            'from M3 up (fastener = "auto" gives M2 and M2.5 a hex nut)')
    if k == "rod-clip" and _eclip(d) is None:
        raise FastenerError(f'fastener "rod-clip" does not exist for a pin of {d:g} mm: '
                            "DIN 6799 e-clips fit rods of 1.4 to 31 mm")
    if k == "printed" and fab.process != "fdm":
        raise FastenerError('fastener "printed" needs process = "fdm" (pins printed with '
                            "the parts)")
    if k == "printed" and fab.layer_gap < PRINTED_MIN_GAP - 1e-9:
        raise FastenerError(f"a printed pin needs a layer_gap of at least {PRINTED_MIN_GAP:g} "
                            f"mm (the print clearance between stacked parts and under its "
                            f"cap), got {fab.layer_gap:g}: with less the parts print fused")
    if k == "printed" and fab.clearance > PRINTED_CAP_RIM * 2 - 1.0 + 1e-9:
        raise FastenerError(f"a printed pin's cap (Ø{d + 2 * PRINTED_CAP_RIM:g} mm) holds in "
                            f"a hole of at most {d + 2 * PRINTED_CAP_RIM - 1.0:g} mm: a "
                            f"clearance of {fab.clearance:g} mm lets it through")
    return make(fab, d)


def _locknut(fab: Fabrication, d: float) -> Fastener:
    dk, k, wod, wt, m, e, nut = _BOLT[round(d, 3)]
    size = f"M{d:g}"

    def bom(f: Fastener, stack: float):
        bolt, cut = bolt_length(fab, stack, f)
        items = ((f"{size}x{bolt:g} button head bolt ISO 7380", 1), (f"{size} {nut}", 1),
                 (f"{size} washer DIN 125", 2))
        trim = f", cut to {cut:g} mm" if cut < bolt else ""
        text = f"{size}x{bolt:g} bolt{trim} + {size} {nut} + 2 washers (stack {stack:.1f} mm)"
        return text, items, cut - stack - wt

    return Fastener("locknut", size, d, wt + k, wt + m + 1.0, 0.5 * max(dk, wod, e),
                    f"ISO 7380 {size} button head bolt, {nut}, 2 DIN 125 washers", True,
                    End("head", wt + k, max(dk, wod)), End("nut", wt + m + 1.0, max(e, wod)),
                    bom)


def _low_profile(fab: Fabrication, d: float) -> Fastener:
    dc, k, m, e = _LOW[round(d, 3)]
    size = f"M{d:g}"
    end = 0.5  # one thread pitch past the thin nut, at least

    def bom(f: Fastener, stack: float):
        bolt = _standard(BOLT_LENGTHS, stack + m + end)
        cut = bolt if bolt - stack <= m + end + fab.layer_gap + 1e-9 else math.ceil(
            (stack + m + end) * 2) / 2
        trim = f", cut to {cut:g} mm" if cut < bolt else ""
        items = ((f"{size}x{bolt:g} flanged button head bolt ISO 7380-2", 1),
                 (f"{size} thin hex nut DIN 439", 1), ("threadlocker (medium)", 1))
        text = (f"{size}x{bolt:g} flanged bolt{trim} + {size} thin nut DIN 439, threadlocked "
                f"(stack {stack:.1f} mm)")
        return text, items, cut - stack

    return Fastener("low-profile", size, d, k, m + end, 0.5 * max(dc, e),
                    f"ISO 7380-2 {size} flanged button head bolt, DIN 439 thin nut", True,
                    End("head", k, dc), End("nut", m + end, e), bom)


def _chicago(fab: Fabrication, d: float) -> Fastener:
    thread, dh, h = _CHICAGO[round(d, 3)]
    size = f"Ø{d:g} post ({thread})"

    def bom(f: Fastener, stack: float):
        post = _standard(CHICAGO_LENGTHS, stack + AXIAL_PLAY)
        play = post - stack
        items = ((f"Chicago screw, post Ø{d:g} x {post:g} mm, {thread} screw", 1),)
        shim = f", {play:.1f} mm axial play: add a washer" if play > 1.0 + 1e-9 else ""
        return (f"Chicago screw Ø{d:g} x {post:g} mm ({thread}){shim} (stack {stack:.1f} mm)",
                items, h)

    return Fastener("chicago", size, d, h, h, 0.5 * dh,
                    f"Chicago screw (binding post) Ø{d:g} mm, {thread} screw, heads Ø{dh:g}",
                    True, End("head", h, dh), End("nut", h, dh), bom)


def _shoulder(fab: Fabrication, d: float) -> Fastener:
    thread, dk, k, l2, m, e = _SHOULDER[round(d, 3)]

    def bom(f: Fastener, stack: float):
        sh = _standard(SHOULDER_LENGTHS, stack + AXIAL_PLAY)
        items = ((f"shoulder screw ISO 7379 Ø{d:g} x {sh:g} mm ({thread})", 1),
                 (f"{thread} locknut DIN 985", 1))
        spacer = sh - stack
        note = f", {spacer:.1f} mm shim under the nut" if spacer > 1.0 + 1e-9 else ""
        return (f"shoulder screw Ø{d:g} x {sh:g} mm ({thread}) + {thread} locknut{note} "
                f"(stack {stack:.1f} mm)", items, l2 + (sh - stack))

    return Fastener("shoulder", f"Ø{d:g} shoulder ({thread})", d, k, l2 + 1.0,
                    0.5 * max(dk, e), f"ISO 7379 shoulder screw Ø{d:g} ({thread}), DIN 985 "
                    "locknut on the thread", True, End("head", k, dk),
                    End("nut", l2 + 1.0, e), bom)


def _rivet(fab: Fabrication, d: float) -> Fastener:
    dh, h, wod, wt = _RIVET[round(d, 3)]
    flare = 0.6 * d  # the rolled (set) end, about

    def bom(f: Fastener, stack: float):
        L = _standard(RIVET_LENGTHS, stack + AXIAL_PLAY + wt + flare)
        items = ((f"tubular rivet DIN 7340 Ø{d:g} x {L:g} mm", 1), (f"M{d:g} washer DIN 125", 1))
        return (f"tubular rivet Ø{d:g} x {L:g} mm + washer, set with a flaring tool "
                f"(permanent; stack {stack:.1f} mm)", items, wt + flare)

    return Fastener("rivet", f"Ø{d:g} rivet", d, h, wt + flare, 0.5 * max(dh, wod, 1.6 * d),
                    f"DIN 7340 tubular rivet Ø{d:g} with a DIN 125 washer (permanent)", True,
                    End("head", h, dh), End("nut", wt + flare, max(wod, 1.6 * d)), bom)


def _eclip(d: float) -> tuple[float, float, float, float] | None:
    for (lo, hi), spec in _ECLIP:
        if lo <= d + 1e-9 and d <= hi + 1e-9:
            return spec
    return None


def _rod_clip(fab: Fabrication, d: float) -> Fastener:
    d2, s, d3, m = _eclip(d)  # type: ignore[misc]
    end = AXIAL_PLAY / 2 + max(s, m) + CLIP_LAND  # past each face of the stack

    def bom(f: Fastener, stack: float):
        L = math.ceil((stack + 2 * end) * 10) / 10
        items = ((f"Ø{d:g} mm rod, {L:.1f} mm, 2 grooves Ø{d2:g} x {m:g} mm", 1),
                 (f"e-clip DIN 6799 {d2:g}", 2))
        return (f"Ø{d:g} mm rod {L:.1f} mm long with 2 grooves Ø{d2:g} mm, "
                f"{stack + AXIAL_PLAY:.1f} mm apart (inner faces) + 2 e-clips DIN 6799 {d2:g} "
                f"(stack {stack:.1f} mm)", items, end)

    return Fastener("rod-clip", f"Ø{d:g} rod", d, end, end, 0.5 * d3,
                    f"Ø{d:g} rod with 2 DIN 6799 e-clips ({d2:g})", True,
                    End("head", end, d3), End("nut", end, d3), bom)


def _printed(fab: Fabrication, d: float) -> Fastener:
    """A captive pin printed in place: fused to the lowest part it joins (no foot below),
    its cap one layer gap above the top part (the vertical print clearance)."""
    cap = d + 2 * PRINTED_CAP_RIM

    def bom(f: Fastener, stack: float):
        return (f"printed pin Ø{d:g} mm with a Ø{cap:g} mm cap, printed in place "
                f"(stack {stack:.1f} mm)", (), 0.0)

    return Fastener("printed", f"Ø{d:g} printed", d, fab.layer_gap + PRINTED_CAP, 0.0,
                    0.5 * cap,
                    f"printed captive pin Ø{d:g} mm, cap Ø{cap:g} x {PRINTED_CAP:g} mm", False,
                    End("head", PRINTED_CAP, cap), End("nut", 0.0, d), bom)


_MAKERS = {"locknut": _locknut, "low-profile": _low_profile, "chicago": _chicago,
           "shoulder": _shoulder, "rivet": _rivet, "rod-clip": _rod_clip,
           "printed": _printed}
_TABLES = {"locknut": _BOLT, "low-profile": _LOW, "chicago": _CHICAGO,
           "shoulder": _SHOULDER, "rivet": _RIVET, "rod-clip": None, "printed": None}


def sizes(kind: str) -> tuple[float, ...] | None:
    """The pin diameters a fastener kind comes in (mm), or None: any diameter."""
    table = _TABLES.get(kind)
    return None if table is None else tuple(sorted(table))


# -- what the layering and the parts need -----------------------------------------------


def keepout_radius(fab: Fabrication, f: Fastener | None = None) -> float:
    """Radius of the hardware's footprint disc: its largest diameter plus the design's
    clearance, halved (mm)."""
    return (f or fastener(fab)).radius + 0.5 * fab.clearance


def keepout_layers(fab: Fabrication, f: Fastener | None = None) -> tuple[int, int]:
    """(below, above): how many layers next to a pin's stack its hardware reaches into,
    the nut side below and the head side above, past the layer gap."""
    f = f or fastener(fab)
    pitch = fab.thickness + fab.layer_gap

    def layers(reach: float) -> int:
        return max(0, math.ceil((reach - fab.layer_gap) / pitch - 1e-9))

    return layers(f.below), layers(f.above)


def bolt_length(fab: Fabrication, stack: float, f: Fastener | None = None,
                ) -> tuple[float, float]:
    """(bought bolt length, length to cut it to) for a bolt with a nut through `stack` mm
    of parts: the shortest standard length that passes one thread pitch through the nut;
    cut to length when it would stick out past the room kept free below the stack (else
    the two are equal)."""
    f = f or fastener(fab, "locknut")
    dk, k, wod, wt, m, e, nut = _BOLT[round(f.diameter, 3)]
    need = stack + 2 * wt + m + 1.0
    bolt = _standard(BOLT_LENGTHS, need)
    room = keepout_layers(fab, f)[0] * (fab.thickness + fab.layer_gap) + fab.layer_gap
    cut = bolt if bolt - stack - wt <= room + 1e-9 else math.ceil(need * 2) / 2
    return bolt, cut
