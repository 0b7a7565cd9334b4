"""Meshes of the fabricated parts for the interference check: every part's build123d
solid tessellated once into a watertight manifold3d mesh, with the convex hull and the
bounding core that the broad phase and the certificates use."""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from linkfab.errors import InterferenceError, stage
from linkfab.model.geometry import convex_hull, point_segment_distance

# Tessellation: angular deflection (rad) and absolute chordal deflection (mm). A circle
# of radius r becomes a polygon at most min(LINEAR, r·(1 − cos(ANGULAR/2))) inside it
# (0.0045 mm for a hole of r = 1.6), well below the pin clearances linkfab designs use.
ANGULAR_TOLERANCE = 0.15
LINEAR_TOLERANCE = 0.01
CACHE_SIZE = 4096
"""Meshes kept per process: the 3D check, the report's 3D view and the 3MF writer mesh the
same solids of one build, which is tessellated once (a solid is immutable once made)."""
_CACHE: OrderedDict = OrderedDict()  # (id(solid), tolerances) -> (solid, PartMesh)


@dataclass(frozen=True, eq=False)
class PartMesh:
    """One part as a watertight triangle mesh, in assembly coordinates at x̄.

    Attributes:
        name, kind, component, joint: copied from the part.
        manifold: the mesh as a `manifold3d.Manifold`.
        vertices: mesh vertices, shape (V, 3), float64, mm.
        triangles: vertex indices, shape (T, 3), counter-clockwise seen from outside.
        hull: vertices of the convex hull of `vertices`, shape (H, 3).
        volume: mesh volume, mm³.
        core: a convex polygon (a point, a segment or a rectangle, padded to 4 vertices,
            counter-clockwise), shape (4, 2), such that the part's projection on the
            plane lies within `radius` of it (see `bounding_core`).
        radius: that radius, mm.
        repaired: whether trimesh had to repair the tessellation.
    """

    name: str
    kind: str
    component: str | None
    joint: str | None
    manifold: Any
    vertices: np.ndarray
    triangles: np.ndarray
    hull: np.ndarray
    volume: float
    core: np.ndarray
    radius: float
    repaired: bool = False


def mesh_part(
    part: Any,
    *,
    angular_tolerance: float = ANGULAR_TOLERANCE,
    tolerance: float = LINEAR_TOLERANCE,
) -> PartMesh:
    """Tessellate a part into a watertight manifold mesh.

    Args:
        part: an object with `name`, `kind`, `component`, `joint` and `solid`; the solid
            is a build123d shape (tessellated afresh from a copy, so a coarser mesh
            cached on the shape is never reused), a `trimesh.Trimesh`, a
            `manifold3d.Manifold`, or the path of a mesh file (STL, OBJ, …).
        angular_tolerance: angular deflection of the tessellation, radians.
        tolerance: absolute chordal deflection, mm.
    Returns:
        The PartMesh.
    Raises:
        InterferenceError: the solid cannot be made into a watertight mesh (naming it).
    """
    import manifold3d as m3

    name = str(getattr(part, "name", "?"))
    solid = getattr(part, "solid", part)
    labels = dict(name=name, kind=str(getattr(part, "kind", "part")),
                  component=getattr(part, "component", None), joint=getattr(part, "joint", None))
    key = (id(solid), angular_tolerance, tolerance)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is solid:  # the entry holds the solid: its id is not reused
        _CACHE.move_to_end(key)
        return replace(hit[1], **labels)
    if isinstance(solid, m3.Manifold):
        mf, repaired = solid, False
    else:
        with stage("interference", f"part '{name}'"):
            V, F = _triangles(solid, name, angular_tolerance, tolerance)
            mf, repaired = _to_manifold(V, F, name)
    mesh = mf.to_mesh64()
    V = np.asarray(mesh.vert_properties, dtype=float)[:, :3].copy()
    F = np.asarray(mesh.tri_verts, dtype=np.int64).copy()
    vol = float(mf.volume())
    if len(F) < 4 or not vol > 0:
        raise InterferenceError(f"part '{name}': its mesh encloses no volume")
    hull = _hull(V)
    core, radius = bounding_core(hull[:, :2])
    out = PartMesh(
        **labels,
        manifold=mf,
        vertices=V,
        triangles=F,
        hull=hull,
        volume=vol,
        core=core,
        radius=radius,
        repaired=repaired,
    )
    if hasattr(solid, "wrapped"):  # build123d shapes only: files and trimeshes may change
        _CACHE[key] = (solid, out)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return out


def _triangles(solid: Any, name: str, ang: float, lin: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), triangles (T, 3)) of a build123d shape, trimesh or mesh file."""
    if isinstance(solid, (str, Path)):
        import trimesh

        try:
            solid = trimesh.load(solid, force="mesh")
        except Exception as e:  # noqa: BLE001 - any loader failure is a bad input file
            raise InterferenceError(f"part '{name}': cannot load mesh {solid} ({e})") from None
    if hasattr(solid, "faces") and hasattr(solid, "vertices") and not callable(solid.vertices):
        return np.asarray(solid.vertices, float), np.asarray(solid.faces, np.int64)
    wrapped = getattr(solid, "wrapped", None)
    if wrapped is None:
        raise InterferenceError(f"part '{name}': no solid to mesh (got {type(solid).__name__})")
    from OCP.BRep import BRep_Tool
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Copy
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    shape = BRepBuilderAPI_Copy(wrapped, True, False).Shape()  # fresh: no cached mesh
    BRepMesh_IncrementalMesh(shape, lin, False, ang, True)
    to_face = getattr(TopoDS, "Face_s", None) or TopoDS.Face
    verts, tris, offset = [], [], 0
    ex = TopExp_Explorer(shape, TopAbs_FACE)
    while ex.More():
        face = to_face(ex.Current())
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        ex.Next()
        if tri is None:
            raise InterferenceError(f"part '{name}': a face could not be tessellated")
        trsf = loc.Transformation()
        n = tri.NbNodes()
        verts.append(np.array([tri.Node(i).Transformed(trsf).Coord() for i in range(1, n + 1)]))
        t = np.array([tri.Triangle(i).Get() for i in range(1, tri.NbTriangles() + 1)],
                     dtype=np.int64).reshape(-1, 3) - 1 + offset
        if face.Orientation() == TopAbs_REVERSED:
            t = t[:, [0, 2, 1]]
        tris.append(t)
        offset += n
    if not verts:
        raise InterferenceError(f"part '{name}': the solid has no faces")
    return np.vstack(verts), np.vstack(tris)


def _to_manifold(V: np.ndarray, F: np.ndarray, name: str) -> tuple[Any, bool]:
    """A Manifold from a triangle soup: merged directly, else repaired with trimesh
    (merge vertices, drop degenerate and duplicate faces, close holes, fix winding)."""
    mf = _manifold(V, F, merge=True)
    if mf is not None and mf.volume() > 0:
        return mf, False
    import trimesh

    tm = trimesh.Trimesh(V, F, process=True, validate=True)
    trimesh.repair.fill_holes(tm)  # (these two need networkx, a dependency of linkfab)
    trimesh.repair.fix_normals(tm)
    mf = _manifold(tm.vertices, tm.faces, merge=False) if len(tm.faces) else None
    if not tm.is_watertight or mf is None or not mf.volume() > 0:
        raise InterferenceError(f"part '{name}': its tessellation is not a closed manifold, "
                                "even after repair")
    return mf, True


def _manifold(V: np.ndarray, F: np.ndarray, merge: bool) -> Any:
    """The Manifold of a triangle mesh, or None when manifold3d refuses it. manifold3d 3.x
    returns an object whose `status()` names the error; 4.x raises `ManifoldError`: both
    conventions end here in None, so the caller's repair path runs under either."""
    import manifold3d as m3

    mesh = m3.Mesh64(vert_properties=np.ascontiguousarray(V, dtype=float),
                     tri_verts=np.ascontiguousarray(F, dtype=np.uint64))
    if merge:
        mesh.merge()  # tessellations repeat the vertices of shared edges per face
    refused = getattr(m3, "ManifoldError", None)
    try:
        mf = m3.Manifold(mesh)
    except Exception as e:
        if refused is not None and isinstance(e, refused):
            return None
        raise
    return mf if mf.status() == m3.Error.NoError else None


def _hull(V: np.ndarray) -> np.ndarray:
    """Convex-hull vertices of points V (N, 3), shape (H, 3) (all points if degenerate)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return V[ConvexHull(V).vertices]
    except (QhullError, ValueError):
        return V


def bounding_core(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The smallest of three bounding shapes "convex core ⊕ disc" of 2D points.

    Candidates, from the minimum-area bounding rectangle (axes u ≥ v, centre c): the
    rectangle itself (radius 0), the capsule around its midline (a segment of length
    2(u − v) along the long axis, radius = largest distance of a point to it), and the
    disc about c. The one of least area wins: a capsule for a bar, a disc for a pin or a
    spacer, a rectangle or a capsule for a plate.

    Args:
        points: shape (N, 2) (e.g. the hull of a mesh projected on the plane).
    Returns:
        (core, radius): core vertices shape (4, 2), counter-clockwise, repeated to pad
        a point or a segment; every point lies within radius (mm) of conv(core).
    """

    P = convex_hull(np.asarray(points, dtype=float))
    if len(P) == 1:
        return np.repeat(P, 4, axis=0), 0.0
    edges = np.roll(P, -1, axis=0) - P
    ang = np.arctan2(edges[:, 1], edges[:, 0])
    u = np.stack([np.cos(ang), np.sin(ang)], -1)  # (E, 2) candidate axes
    v = np.stack([-u[:, 1], u[:, 0]], -1)
    pu, pv = P @ u.T, P @ v.T  # (N, E)
    area = (pu.max(0) - pu.min(0)) * (pv.max(0) - pv.min(0))
    k = int(np.argmin(area))
    U, W = u[k], v[k]
    a0, a1, b0, b1 = pu[:, k].min(), pu[:, k].max(), pv[:, k].min(), pv[:, k].max()
    if a1 - a0 < b1 - b0:  # make U the long axis
        U, W = W, -U
        a0, a1, b0, b1 = b0, b1, -a1, -a0
    c = U * (a0 + a1) / 2 + W * (b0 + b1) / 2
    hu, hv = (a1 - a0) / 2, (b1 - b0) / 2
    rect = np.array([c - hu * U - hv * W, c + hu * U - hv * W, c + hu * U + hv * W,
                     c - hu * U + hv * W])
    s0, s1 = c - (hu - hv) * U, c + (hu - hv) * U
    r_cap = float(np.max(point_segment_distance(P, s0, s1)))
    r_disc = float(np.max(np.linalg.norm(P - c, axis=1)))
    cands = [
        (math.pi * r_disc**2, np.repeat(c[None], 4, axis=0), r_disc),
        (4 * (hu - hv) * r_cap + math.pi * r_cap**2, np.array([s0, s1, s1, s0]), r_cap),
        (4 * hu * hv, rect, 0.0),
    ]
    _, core, r = min(cands, key=lambda t: t[0])
    return core, r * (1 + 1e-12) + 1e-12
