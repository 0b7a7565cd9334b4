"""README's table of layer counts: every bundled design × fastener kind, at the design's
pin diameter or the nearest the kind comes in, with each kind's default layer gap (a
Chicago screw's holds its heads: head + 0.3 mm; the others keep the design's). Prints
the Markdown table; an ordinary script, not a test:

    .venv/bin/python tests/bench/fastener_layers.py
"""

from __future__ import annotations

from pathlib import Path

import tomlkit

import linkfab
from linkfab.errors import LinkfabError
from linkfab.model.design import MIN_WEB
from linkfab.model.hardware import KINDS, sizes

ROOT = Path(__file__).resolve().parents[2]


def count(text: str, kind: str) -> str:
    doc = tomlkit.parse(text)
    fab = doc.setdefault("fabrication", tomlkit.table())
    d = float(fab.get("pin_diameter", linkfab.Fabrication.pin_diameter))
    if fab.get("process") == "fdm" and kind != "printed":
        fab.pop("fastener", None)
    at = sizes(kind)
    near = d if at is None or d in at else min(at, key=lambda s: (abs(s - d), s))
    fab["pin_diameter"] = near
    if kind == "printed":  # the fdm preset's clearance, whatever the laser design says
        fab["process"], fab["preset"], fab["clearance"] = "fdm", "fdm", 0.6
    hole = near + float(fab.get("clearance", linkfab.Fabrication.clearance))
    if float(fab.get("bar_width", linkfab.Fabrication.bar_width)) < hole + 2 * MIN_WEB:
        fab["bar_width"] = hole + 2 * MIN_WEB  # the least web around the larger holes
    fab["fastener"] = kind
    try:
        lk = linkfab.loads(tomlkit.dumps(doc), source="t.toml")
        lay = linkfab.assign_layers(lk, linkfab.simulate(lk))
    except LinkfabError as e:
        return f"— ({str(e)[:30]})"
    return f"{lay.count}" + ("" if near == d else f" (Ø{near:g})")


def main() -> None:
    print("| design | " + " | ".join(KINDS) + " |")
    print("|---" * (len(KINDS) + 1) + "|")
    for p in sorted((ROOT / "designs").glob("*.toml")):
        text = p.read_text(encoding="utf-8")
        lk = linkfab.load(p)
        if len(lk.components) > 12:
            continue  # the strandbeest: its layering alone takes 10 s per kind
        d = lk.fabrication.pin_diameter
        print(f"| {lk.name} (Ø{d:g}) | " + " | ".join(count(text, k) for k in KINDS) + " |")


if __name__ == "__main__":
    main()
