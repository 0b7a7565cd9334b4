"""Time `linkfab.build` per stage on the bundled Jansen leg and three-leg strandbeest.

    .venv/bin/python tests/bench/bench_build.py [DESIGN...]

Targets (2-core machine, design file to all files, CAD kernel import included): Jansen
leg < 10 s, strandbeest < 30 s. When the layering stage refuses a design, its parts and
exports are still timed on a stand-in layering (every component on its own layer, the
worst case for pins and spacers), with the interference check skipped.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

t_import = time.perf_counter()
import linkfab.pipeline.batch as B
import linkfab.pipeline.progress as P
from linkfab.errors import LayeringError

t_import = time.perf_counter() - t_import
DEFAULT = [ROOT / "designs" / "jansen-leg.toml", ROOT / "designs" / "strandbeest-3leg.toml"]


def own_layers(lk, motion=None):
    layer = {c: i for i, c in enumerate(lk.components)}
    pins = {
        j: (min(layer[c] for c in lk.components_of(j)), max(layer[c] for c in lk.components_of(j)))
        for j in lk.pins
    }
    return SimpleNamespace(layer=layer, pins=pins, count=len(layer), optimal=False)


def main(paths):
    print(f"import linkfab: {t_import:.3f} s")
    for p in paths:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            note = ""
            try:
                res = B.build(p, Path(d) / "out", progress=False)
            except LayeringError as e:
                import linkfab.layers

                note = f"  (layering refused: {str(e)[:100]}...; stand-in layering, no check)"
                real = linkfab.layers.assign_layers
                linkfab.layers.assign_layers = own_layers
                try:
                    t0 = time.perf_counter()
                    res = B.build(p, Path(d) / "out", progress=False, no_check=True)
                finally:
                    linkfab.layers.assign_layers = real
            wall = time.perf_counter() - t0
            print(
                f"{Path(p).name}: {wall:.2f} s wall, {len(res.parts)} parts, "
                f"{res.layering.count} layers, {len(res.files) + 1} files{note}"
            )
            print(P.timings_text(res.timings))


if __name__ == "__main__":
    main([Path(a) for a in sys.argv[1:]] or DEFAULT)
