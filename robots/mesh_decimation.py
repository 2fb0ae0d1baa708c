"""Decimation of a robot's visual mesh part by part, so that no part falls apart into floating fragments.

The viewer sends each mesh with at most ``max_faces`` triangles (:func:`robots.viewer.simplified_mesh`).
One quadric decimation of a whole mesh (fast-simplification) spends the budget where the
error is least, and it has no boundary quadrics: an open sheet (a panel of Baxter's pedestal
column, 88 triangles covering 0.32 m^2) collapses into a sliver, and small parts (the wheels'
brackets) leave pieces hanging in the air. Decimated to 3000 triangles, ``PEDESTAL.DAE`` kept
69 % of its area, its column panels 1-3 % (tests/robots/test_mesh_decimation.py).

So :func:`decimate` welds the vertices (COLLADA repeats them at every seam), splits the mesh
into its connected parts and decimates each part to its share of the budget (its share of the
faces). A part whose decimation keeps less than :data:`KEEP_AREA` of its area is dropped
when it is small (under :data:`SMALL_PART` of the mesh's area: a missing bracket, not a
fragment), kept whole when it is cheap (at most :data:`CHEAP_FACES` triangles: the pedestal's
column panels), else kept decimated (a large part). Edge collapses can also split a part: its
pieces under :data:`FRAGMENT` of the part's area are dropped.
"""

from __future__ import annotations

import fast_simplification
import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components

#: Least share of a part's area its decimation keeps (else a larger target, or the part whole).
KEEP_AREA = 0.8
#: Passes of :func:`decimate`, each with a smaller share when the last went over the budget.
PASSES = 4
#: A part with at most this many triangles that decimation spoils is kept whole.
CHEAP_FACES = 128
#: A part under this share of the mesh's area that decimation spoils is dropped.
SMALL_PART = 0.01
#: A piece a decimated part came apart into, holding under this share of the part's area, is dropped.
FRAGMENT = 0.02
#: Vertices closer than this [m] are one vertex.
WELD_TOLERANCE = 1e-6


def weld(vertices: np.ndarray, faces: np.ndarray, tolerance: float = WELD_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices: ``(vertices (n, 3), faces (m, 3))`` with each position once."""
    keys = np.round(np.asarray(vertices, dtype=np.float64) / tolerance).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return np.asarray(vertices, dtype=np.float64)[first], inverse.reshape(-1)[np.asarray(faces)]


def parts(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """The connected part of each face, shape (m,) int (faces sharing a vertex are connected)."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    graph = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    return connected_components(graph, directed=False)[1][faces[:, 0]]


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of each face, shape (m,)."""
    corners = np.asarray(vertices, dtype=np.float64)[faces]
    return 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)


def _without_fragments(vertices: np.ndarray, faces: np.ndarray, area: float) -> tuple[np.ndarray, np.ndarray]:
    """A decimated part without the pieces it came apart into that hold under :data:`FRAGMENT` of its area."""
    if len(faces) == 0:
        return vertices, faces
    label = parts(len(vertices), faces)
    pieces = np.bincount(label, weights=face_areas(vertices, faces))
    return vertices, faces[pieces[label] >= FRAGMENT * area]


Part = tuple[np.ndarray, np.ndarray, float]  # vertices (k, 3), faces (l, 3) indexing them, area [m^2]


def _decimated_part(part: Part, target: int, mesh_area: float) -> tuple[np.ndarray, np.ndarray] | None:
    """One part ``(vertices, faces, area)`` at about ``target`` faces, whole, or None (dropped): see the module docstring."""
    vertices, faces, area = part
    if target >= len(faces):
        return vertices, faces
    out_vertices, out_faces = fast_simplification.simplify(vertices, faces.astype(np.int32), target_count=max(target, 1))
    out_vertices, out_faces = _without_fragments(np.asarray(out_vertices, dtype=np.float64), np.asarray(out_faces), area)
    if len(out_faces) and face_areas(out_vertices, out_faces).sum() >= KEEP_AREA * area:
        return out_vertices, out_faces
    if area < SMALL_PART * mesh_area:
        return None  # a bracket: missing rather than a remnant floating in the air
    if len(faces) <= CHEAP_FACES:
        return vertices, faces  # a panel: decimation collapses its open border into a sliver
    return out_vertices, out_faces  # a large part, decimated with some loss: still one piece


def split(vertices: np.ndarray, faces: np.ndarray) -> list[Part]:
    """The mesh's connected parts, each ``(vertices (k, 3), faces (l, 3) indexing them, area)``."""
    label = parts(len(vertices), faces)
    order = np.argsort(label, kind="stable")
    bounds = np.searchsorted(label[order], np.arange(int(label.max()) + 2))
    out = []
    for first, end in zip(bounds[:-1], bounds[1:], strict=True):
        used, local = np.unique(faces[order[first:end]], return_inverse=True)
        local = local.reshape(-1, 3)
        out.append((vertices[used], local, float(face_areas(vertices[used], local).sum())))
    return out


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A mesh decimated part by part to at most about ``max_faces`` triangles (see the module docstring).

    Parts kept whole, or that decimation cannot take down to their target, take the first pass
    over the budget; the parts that met their target then get a smaller share (at most
    :data:`PASSES` passes in all). A mesh of many tiny parts (Baxter's elbow: 1400 parts of a
    few triangles) may stay over it, as it did before.

    Args:
        vertices: shape (n, 3) [m].
        faces: shape (m, 3), vertex indices.
        max_faces: the triangle budget.

    Returns:
        ``(vertices (n', 3) float64, faces (m', 3) int64)``, welded.
    """
    vertices, faces = weld(vertices, faces)
    if len(faces) <= max_faces:
        return vertices, faces
    pieces = split(vertices, faces)
    mesh_area = sum(area for _, _, area in pieces)
    share = max_faces / len(faces)
    # A part kept whole, dropped, or that did not come down to its target keeps its result in
    # later passes (a smaller target would not change it); only the others are decimated again.
    fixed: dict[int, tuple[np.ndarray, np.ndarray] | None] = {}
    for _ in range(PASSES):
        kept, flexible = [], 0
        for k, piece in enumerate(pieces):
            target = int(round(share * len(piece[1])))
            result = fixed[k] if k in fixed else _decimated_part(piece, target, mesh_area)
            if result is not None and len(result[1]) <= max(target, 1) < len(piece[1]):
                flexible += len(result[1])
            else:
                fixed[k] = result
            if result is not None:
                kept.append(result)
        over = sum(len(f) for _, f in kept) - max_faces
        if over <= 0 or flexible == 0:
            break
        # Only the parts that met their target shrink with the share: they take the whole excess.
        share *= max(0.2, 1.0 - over / flexible)
    offsets = np.cumsum([0] + [len(v) for v, _ in kept])
    out_faces = np.concatenate([f + o for (_, f), o in zip(kept, offsets, strict=False)])
    return np.concatenate([v for v, _ in kept]), out_faces.astype(np.int64)
