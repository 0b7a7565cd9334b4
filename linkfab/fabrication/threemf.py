"""3MF export: parts as named objects of one 3MF package, in millimetres.

A 3MF file (3MF Consortium, core specification 1.x) is a zip package (Open Packaging
Conventions) of three files: ``[Content_Types].xml``, ``_rels/.rels`` pointing at the
model, and ``3D/3dmodel.model``: a ``<model unit="millimeter">`` whose resources hold one
``<object type="model" name="...">`` with its triangle mesh per part, and whose build
places one ``<item>`` per object. Slicers keep the names, so a plate of parts arrives as
separate, named objects (an STL is one anonymous triangle soup).

The package is written with the standard library (zipfile, XML text), so a build needs
no XML library: trimesh's 3MF reader (which needs lxml) is used only by the tests, to
read the files back. Entries carry a fixed timestamp, so the same meshes give the same
bytes (report.json records every file's sha256).
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from linkfab import __version__
from linkfab.errors import LinkfabError, stage
from linkfab.fabrication.export import SHEET_GAP, Sheet
from linkfab.fabrication.meshes import mesh_part
from linkfab.fabrication.parts import Part

CORE_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
MODEL_PATH = "3D/3dmodel.model"
MODEL_REL = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"
MODEL_TYPE = "application/vnd.ms-package.3dmanufacturing-3dmodel+xml"
RELS_TYPE = "application/vnd.openxmlformats-package.relationships+xml"
_STAMP = (1980, 1, 1, 0, 0, 0)  # zip entries: a fixed time, reproducible bytes

_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    f'<Default Extension="rels" ContentType="{RELS_TYPE}"/>'
    f'<Default Extension="model" ContentType="{MODEL_TYPE}"/>'
    "</Types>\n"
)
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    f'<Relationship Target="/{MODEL_PATH}" Id="rel0" Type="{MODEL_REL}"/>'
    "</Relationships>\n"
)


def write_3mf(meshes: Mapping[str, Any], path: str | Path, *, title: str | None = None,
              ) -> None:
    """Write meshes as one 3MF package: one named object per entry, in millimetres.

    Each mesh is placed where it is (the build items carry no transform): the caller
    passes them laid out on a print plate (`on_sheet`, `in_a_row`) or in the assembly.
    Triangles that repeat a vertex (no area; the specification forbids them) are left
    out. The file is written in place: atomic writers wrap it (`outdir.write_atomic`,
    `outdir.Staging`).

    Args:
        meshes: object name -> `trimesh.Trimesh` (or anything with `vertices` (V, 3) in
            mm and `faces` (T, 3), counter-clockwise seen from outside), in file order.
        path: the .3mf file.
        title: the model's Title metadata (none when None).
    Raises:
        LinkfabError: no meshes, an empty name, a mesh without triangles or with
            non-finite vertices (naming it).
    """
    if not meshes:
        raise LinkfabError(f"3MF {path}: no parts to write")
    parts = [(f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" '
              f'xml:lang="en-US" xmlns="{CORE_NS}">\n')]
    if title:
        parts.append(f'<metadata name="Title">{escape(title)}</metadata>\n')
    parts.append(f'<metadata name="Application">linkfab {escape(__version__)}</metadata>\n')
    parts.append("<resources>\n")
    for k, (name, mesh) in enumerate(meshes.items(), start=1):
        V, F = _arrays(name, mesh, path)
        parts.append(f'<object id="{k}" type="model" name={quoteattr(name)}>'
                     "<mesh><vertices>\n")
        parts.append("".join(f'<vertex x="{x:.9g}" y="{y:.9g}" z="{z:.9g}"/>\n'
                             for x, y, z in V.tolist()))
        parts.append("</vertices><triangles>\n")
        parts.append("".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>\n'
                             for a, b, c in F.tolist()))
        parts.append("</triangles></mesh></object>\n")
    parts.append("</resources>\n<build>\n")
    parts += [f'<item objectid="{k}"/>\n' for k in range(1, len(meshes) + 1)]
    parts.append("</build>\n</model>\n")
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, text in (("[Content_Types].xml", _CONTENT_TYPES), ("_rels/.rels", _RELS),
                           (MODEL_PATH, "".join(parts))):
            info = zipfile.ZipInfo(name, date_time=_STAMP)
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, text.encode("utf-8"))


def _arrays(name: str, mesh: Any, path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float, triangles (T, 3) int) of one mesh, checked."""
    if not isinstance(name, str) or not name.strip():
        raise LinkfabError(f"3MF {path}: an object without a name ({name!r})")
    V = np.asarray(mesh.vertices, dtype=float).reshape(-1, 3)
    F = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if not np.isfinite(V).all():
        raise LinkfabError(f"3MF {path}: part '{name}' has non-finite vertices")
    if len(F) and (F.min() < 0 or F.max() >= len(V)):
        raise LinkfabError(f"3MF {path}: part '{name}' has triangles of missing vertices")
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    if not len(F):
        raise LinkfabError(f"3MF {path}: part '{name}' has no triangles")
    return V, F


# -- meshes of linkfab parts ---------------------------------------------------------------


def part_meshes(parts: Iterable[Part]) -> dict[str, Any]:
    """Each part as a watertight `trimesh.Trimesh` in its print orientation
    (`export.flat_solid`: lying flat on z = 0, x-y as in the design plane; pins standing
    on z = 0), tessellated like the interference check's meshes (`meshes.mesh_part`).

    Returns:
        part name -> mesh, in the order of `parts`.
    """
    import trimesh


    out = {}
    for p in parts:
        with stage("write", f"3MF mesh of part '{p.name}'"):
            pm = mesh_part(p)  # as the 3D check meshed it (once per build), laid flat
            out[p.name] = trimesh.Trimesh(pm.vertices - [0.0, 0.0, p.z[0]], pm.triangles,
                                          process=False)
    return out


def on_sheet(meshes: Mapping[str, Any], sheet: Sheet) -> dict[str, Any]:
    """The meshes of a sheet's or print bed's parts (design x-y, as from `part_meshes` or
    the parts' STL files) turned and moved to their placements, as `write_plate_stl` does.

    Returns:
        part name -> placed copy, in the order of `sheet.placements`.
    """
    out = {}
    for pl in sheet.placements:
        c, s = math.cos(pl.angle), math.sin(pl.angle)
        M = np.array([[c, -s, 0, pl.shift[0]], [s, c, 0, pl.shift[1]], [0, 0, 1, 0],
                      [0, 0, 0, 1]])
        out[pl.name] = meshes[pl.name].copy().apply_transform(M)
    return out


def in_a_row(meshes: Mapping[str, Any], gap: float = SHEET_GAP) -> dict[str, Any]:
    """The meshes side by side along +x, `gap` mm apart (bounding boxes), each moved so
    its lowest x-y corner sits at (x, 0) and its lowest z on z = 0: a layout without
    overlap for a file of all parts (a slicer arranges them on its bed)."""
    out, x = {}, 0.0
    for name, m in meshes.items():
        lo, hi = np.asarray(m.bounds, dtype=float)
        out[name] = m.copy().apply_translation([x - lo[0], -lo[1], -lo[2]])
        x += float(hi[0] - lo[0]) + gap
    return out


def laid_flat(parts: Iterable[Part], sheet: Sheet | None = None) -> dict[str, Any]:
    """The flat parts (components and spacers) of `parts` as meshes laid flat for
    printing: placed as on `sheet` (a print bed of the build) when given, else side by
    side (`in_a_row`).

    Args:
        parts: a `PartSet` or any parts; parts without a profile (pins) are left out.
        sheet: a bed from the layout (`export.nest`); its parts must be among `parts`.
    """
    flat = [p for p in parts if p.flat]
    if sheet is not None:
        on = {pl.name for pl in sheet.placements}
        return on_sheet(part_meshes(p for p in flat if p.name in on), sheet)
    return in_a_row(part_meshes(flat))
