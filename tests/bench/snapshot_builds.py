"""Fingerprints of every bundled design's build, to prove that a refactoring changed no
output: the volume and bounding box of every STEP and STL, the DXF entities, the BOM,
report.json without times, versions and hashes, the trajectories, layer counts and
clearances. Not a pytest test (it builds everything: about a minute).

    python tests/bench/snapshot_builds.py save before.json   (from the checkout)
    python tests/bench/snapshot_builds.py compare before.json
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

import linkfab

ROOT = Path.cwd()  # run from the checkout to fingerprint
SKIP_KEYS = {"timings", "versions", "sha256", "files", "seconds", "source", "mesh_seconds",
             "prepare_seconds", "pair_poses_per_second"}


def _clean(v):
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items() if k not in SKIP_KEYS}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    if isinstance(v, float):
        return round(v, 6)
    return v


def _step(path: Path) -> dict:
    import build123d as bd

    shape = bd.import_step(str(path))
    bb = shape.bounding_box()
    return {"volume": round(shape.volume, 3),
            "bbox": [round(x, 4) for x in (*tuple(bb.min), *tuple(bb.max))]}


def _stl(path: Path) -> dict:
    import trimesh

    m = trimesh.load(path, force="mesh")
    return {"volume": round(float(m.volume), 3),
            "bbox": [round(float(x), 4) for x in m.bounds.reshape(-1)]}


def _dxf(path: Path) -> list:
    import ezdxf

    doc = ezdxf.readfile(path)
    out = []
    for e in doc.modelspace():
        t = e.dxftype()
        if t == "CIRCLE":
            geo = [round(e.dxf.center.x, 4), round(e.dxf.center.y, 4), round(e.dxf.radius, 4)]
        elif t == "LWPOLYLINE":
            geo = [[round(v, 4) for v in p] for p in e.get_points()]
        elif t == "TEXT":
            geo = [e.dxf.text, round(e.dxf.height, 4)]
        else:
            geo = []
        out.append([e.dxf.layer, t, geo])
    return sorted(out, key=json.dumps)


def snapshot() -> dict:
    snap = {}
    with tempfile.TemporaryDirectory() as tmp:
        for design in sorted((ROOT / "designs").glob("*.toml")):
            lk = linkfab.load(design)
            m = linkfab.simulate(lk)
            out = Path(tmp) / design.stem
            res = linkfab.build(design, out, progress=False)
            files = {}
            for f in sorted(out.rglob("*")):
                rel = str(f.relative_to(out))
                if f.suffix == ".step":
                    files[rel] = _step(f)
                elif f.suffix == ".stl":
                    files[rel] = _stl(f)
                elif f.suffix == ".dxf":
                    files[rel] = _dxf(f)
                elif f.name == "bom.csv":
                    files[rel] = f.read_text()
            rep = json.loads((out / "report.json").read_text())
            snap[design.stem] = {
                "positions": np.round(m.positions, 9).tolist(),
                "layers": res.layering.count,
                "report": _clean(rep),
                "files": files,
            }
            print(f"{design.stem}: {len(files)} files", file=sys.stderr)
    return snap


def compare(a: dict, b: dict, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        diffs = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                diffs.append(f"{path}/{k}: only in {'after' if k in b else 'before'}")
            else:
                diffs += compare(a[k], b[k], f"{path}/{k}")
        return diffs
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in compare(x, y, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        return [] if abs(a - b) <= 1e-6 * max(1.0, abs(a)) else [f"{path}: {a} -> {b}"]
    return [] if a == b else [f"{path}: {str(a)[:80]} -> {str(b)[:80]}"]


if __name__ == "__main__":
    mode, file = sys.argv[1], Path(sys.argv[2])
    now = snapshot()
    if mode == "save":
        file.write_text(json.dumps(now))
    else:
        diffs = compare(json.loads(file.read_text()), now)
        print("\n".join(diffs[:50]) or "no differences")
        print(f"{len(diffs)} differences")
        sys.exit(1 if diffs else 0)
