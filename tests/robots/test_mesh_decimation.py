"""robots.mesh_decimation: Baxter's pedestal decimated without floating fragments or a vanished column.

One quadric decimation of the whole ``PEDESTAL.DAE`` (what the viewer did before) collapses its
column's open panels into slivers (3 % of the column's area left) and leaves bits of its wheels'
brackets in the air (pieces with under 1 % of the part they came from). These tests measure
both on the mesh the viewer sends, against the original, with their own geometry code.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from robots.mesh_decimation import decimate
from robots.viewer import simplified_mesh, visual_model


def _areas(vertices, faces):
    corners = np.asarray(vertices, dtype=np.float64)[faces]
    return 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)


def _pieces(vertices, faces):
    """Connected pieces of each face, vertices merged by position (1 um)."""
    _, inverse = np.unique(np.round(np.asarray(vertices, dtype=np.float64) * 1e6), axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    n = int(faces.max()) + 1
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    graph = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1][faces[:, 0]]


@pytest.fixture(scope="module")
def pedestal(arm):
    """The original pedestal mesh: mesh path, vertices, faces."""
    geometry = next(g for g in visual_model(arm).geometryObjects if g.name == "pedestal_0")
    shape = geometry.geometry
    vertices = np.asarray(shape.vertices(), dtype=np.float64)
    faces = np.array([[t[0], t[1], t[2]] for t in (shape.tri_indices(i) for i in range(shape.num_tris))])
    return geometry.meshPath, vertices, faces


@pytest.mark.parametrize("max_faces", [800, 3000])
def test_the_pedestal_column_keeps_its_area(pedestal, max_faces):
    """The column (0.2 m to 0.55 m below the pedestal's top) keeps at least 80 % of its area (before: 3 %)."""
    mesh_path, vertices, faces = pedestal
    out_vertices, out_faces, _ = simplified_mesh(mesh_path, max_faces)

    def column_area(v, f):
        z = np.asarray(v, dtype=np.float64)[f].mean(axis=1)[:, 2]
        return _areas(v, f)[(z > -0.55) & (z < -0.2)].sum()

    assert column_area(out_vertices, out_faces) >= 0.8 * column_area(vertices, faces)
    # Its 53 parts cannot all come down to 800 triangles without collapsing: a little over is the price.
    assert len(out_faces) <= 2 * max_faces


@pytest.mark.parametrize("max_faces", [800, 3000])
def test_no_floating_fragments_of_the_pedestal(pedestal, max_faces):
    """Every piece of the decimated pedestal holds >= 1 % of the original part it lies on, and every
    large part (>= 1 % of the mesh) keeps >= 10 % of its area (before: pieces of 0 %, parts of 0.3 %)."""
    mesh_path, vertices, faces = pedestal
    out_vertices, out_faces, _ = simplified_mesh(mesh_path, max_faces)
    out_vertices, out_faces = out_vertices.astype(np.float64), out_faces.astype(np.int64)
    part = _pieces(vertices, faces)
    part_area = np.bincount(part, _areas(vertices, faces))
    _, nearest = cKDTree(vertices[faces].mean(axis=1)).query(out_vertices[out_faces].mean(axis=1))
    source = part[nearest]  # the original part each decimated face lies on
    areas = _areas(out_vertices, out_faces)
    piece = _pieces(out_vertices, out_faces)
    fragments = []
    for k in np.unique(piece):
        mask = piece == k
        origin = np.bincount(source[mask]).argmax()
        if areas[mask].sum() < 0.01 * part_area[origin]:
            fragments.append((int(mask.sum()), float(areas[mask].sum() / part_area[origin])))
    assert not fragments, f"{len(fragments)} floating fragments (faces, share of their part): {fragments[:5]}"
    kept = np.bincount(source, areas, minlength=len(part_area)) / part_area
    large = part_area >= 0.01 * part_area.sum()
    assert kept[large].min() >= 0.1, np.round(kept[large], 3)


def test_a_coarse_open_panel_is_kept_whole():
    """A 2-triangle panel of 1 m^2 beside a fine sphere survives a budget that its share would collapse."""
    u, w = np.meshgrid(np.linspace(0, np.pi, 60), np.linspace(0, 2 * np.pi, 60), indexing="ij")
    sphere = np.column_stack([np.sin(u).ravel() * np.cos(w).ravel(), np.sin(u).ravel() * np.sin(w).ravel(), np.cos(u).ravel()])
    grid = np.arange(60 * 60).reshape(60, 60)
    quads = np.stack([grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]], axis=-1).reshape(-1, 4)
    sphere_faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    panel = np.array([[3.0, 0, 0], [4.0, 0, 0], [4.0, 1.0, 0], [3.0, 1.0, 0]])
    vertices = np.vstack([sphere, panel])
    faces = np.vstack([sphere_faces, len(sphere) + np.array([[0, 1, 2], [0, 2, 3]])])
    out_vertices, out_faces = decimate(vertices, faces, 400)
    assert len(out_faces) < 0.1 * len(faces)  # the sphere was decimated
    on_panel = out_vertices[out_faces].mean(axis=1)[:, 0] > 2.5
    assert np.isclose(_areas(out_vertices, out_faces)[on_panel].sum(), 1.0)


def test_a_mesh_within_the_budget_is_only_welded():
    """Coincident vertices are merged; the faces stay."""
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    faces = np.array([[0, 1, 2], [3, 5, 4]])
    out_vertices, out_faces = decimate(vertices, faces, 100)
    assert len(out_vertices) == 4 and len(out_faces) == 2
    np.testing.assert_allclose(_areas(out_vertices, out_faces), [0.5, 0.5])
