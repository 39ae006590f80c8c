"""Mesh generators, quadratic promotion, validation and file round trips."""

from __future__ import annotations

import os

import meshio
import numpy as np
import pytest

import jaxmorph  # noqa: F401  (float64)
from jaxmorph.elements import element_geometry
from jaxmorph.errors import MeshError, RegionError
from jaxmorph.mesh import (
    Mesh,
    annulus,
    boundary_facets,
    box,
    check_mesh,
    cylinder,
    facet_counts,
    orient_cells,
    quarter_cylinder,
    read_mesh,
    rectangle,
    to_quadratic,
    tube,
    unit_square,
    write_mesh,
)
from jaxmorph.scenarios.stomach.geometry import split_left_right


def volume(mesh, degree=None):
    return float(element_geometry(mesh, degree=degree).wdet.sum())


def assert_positive(mesh):
    g = element_geometry(mesh)  # raises on a non-positive Jacobian
    assert np.all(g.wdet > 0)
    check_mesh(mesh)  # also the vertex Jacobians of quadratic cells


def facet_key(f, nv):
    return {tuple(sorted(r[:nv])) for r in np.asarray(f).tolist()}


def assert_conforming(mesh, expect_sets):
    """Each facet is shared by 1 or 2 cells and the boundary is exactly the union of the sets."""
    counts = facet_counts(mesh.cells, mesh.cell_type)
    assert set(np.unique(counts)) <= {1, 2}
    nv = mesh.dim  # vertices per facet
    bnd, _, _ = boundary_facets(mesh.cells, mesh.cell_type)
    union = set().union(*(facet_key(mesh.facet_set(s), nv) for s in expect_sets))
    assert facet_key(bnd, nv) == union
    assert sum(len(mesh.facet_set(s)) for s in expect_sets) == len(bnd)  # sets are disjoint


def flux_of_x(mesh, sets):
    """Σ over boundary facets of ∫ x·n dA using the straight facets (= dim × volume if outward)."""
    total = 0.0
    for s in sets:
        f = mesh.facet_set(s)
        X = mesh.points[f[:, : mesh.dim]]
        if mesh.dim == 2:
            d = X[:, 1] - X[:, 0]
            n = np.stack([d[:, 1], -d[:, 0]], axis=1)  # |n| = length
        else:
            n = 0.5 * np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0])  # |n| = area
        total += float(np.sum(np.einsum("fd,fd->f", X.mean(axis=1), n)))
    return total


# ------------------------------------------------------------------------------------------
# rectangles and boxes
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cell_type", ["tri3", "tri6"])
def test_rectangle_area_facets_conformity(cell_type):
    m = rectangle(5, 3, size=(2.0, 0.5), cell_type=cell_type)
    assert m.n_cells == 2 * 5 * 3
    assert volume(m) == pytest.approx(1.0, rel=1e-14)
    assert_positive(m)
    P = m.points
    for name, axis, value in [("left", 0, 0.0), ("right", 0, 2.0), ("bottom", 1, 0.0), ("top", 1, 0.5)]:
        nodes = m.facet_nodes(name)
        assert np.allclose(P[nodes, axis], value, atol=1e-14)
    assert len(m.facet_set("left")) == 3 and len(m.facet_set("top")) == 5
    assert_conforming(m, ["left", "right", "bottom", "top"])
    lin = rectangle(5, 3, size=(2.0, 0.5))
    assert flux_of_x(lin, ["left", "right", "bottom", "top"]) == pytest.approx(2 * 1.0)  # outward


def test_unit_square_counts():
    m = unit_square(4)
    assert m.n_points == 25 and m.n_cells == 32 and m.cell_type == "tri3"
    m6 = unit_square(4, cell_type="tri6", size=(3.0, 2.0))
    # vertices + edges: 25 + (horizontal 20 + vertical 20 + diagonals 16)
    assert m6.n_points == 25 + 56
    assert volume(m6) == pytest.approx(6.0, rel=1e-14)


@pytest.mark.parametrize("cell_type", ["tet4", "tet10"])
def test_box_volume_facets_conformity(cell_type):
    m = box(3, 2, 4, size=(1.5, 1.0, 2.0), cell_type=cell_type, origin=(1.0, -1.0, 0.5))
    assert m.n_cells == 6 * 3 * 2 * 4
    assert volume(m) == pytest.approx(3.0, rel=1e-14)
    assert_positive(m)
    lo, hi = np.array([1.0, -1.0, 0.5]), np.array([2.5, 0.0, 2.5])
    for a, ax in enumerate("xyz"):
        assert np.allclose(m.points[m.facet_nodes(f"{ax}min"), a], lo[a], atol=1e-14)
        assert np.allclose(m.points[m.facet_nodes(f"{ax}max"), a], hi[a], atol=1e-14)
    sets = [f"{ax}{s}" for ax in "xyz" for s in ("min", "max")]
    assert_conforming(m, sets)
    assert m.facet_set("xmin").shape == (2 * 2 * 4, 3 if cell_type == "tet4" else 6)


def test_box_facets_outward():
    m = box(3, 3, 2, size=(1.0, 2.0, 0.5), origin=(0.3, 0.1, -0.2))
    sets = [f"{ax}{s}" for ax in "xyz" for s in ("min", "max")]
    assert flux_of_x(m, sets) == pytest.approx(3 * volume(m), rel=1e-12)
    f = m.facet_set("zmin")
    X = m.points[f]
    n = np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0])
    assert np.all(n[:, 2] < 0)


def test_to_quadratic_dedups_edges():
    nx, ny, nz = 3, 4, 2
    lin = box(nx, ny, nz, size=(1.0, 2.0, 3.0))
    quad = to_quadratic(lin)
    n_vert = (nx + 1) * (ny + 1) * (nz + 1)
    axis_edges = nx * (ny + 1) * (nz + 1) + (nx + 1) * ny * (nz + 1) + (nx + 1) * (ny + 1) * nz
    face_diagonals = nx * ny * (nz + 1) + nx * (ny + 1) * nz + (nx + 1) * ny * nz
    body_diagonals = nx * ny * nz
    assert quad.n_points == n_vert + axis_edges + face_diagonals + body_diagonals
    assert quad.cell_type == "tet10" and np.array_equal(quad.cells[:, :4], lin.cells)
    # straight midpoints in VTK edge order
    P, c = quad.points, quad.cells
    for m, (i, j) in enumerate([(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]):
        assert np.allclose(P[c[:, 4 + m]], 0.5 * (P[c[:, i]] + P[c[:, j]]), atol=1e-15)
    # facets: vertices kept, midpoints of edges 01, 12, 20 of the face
    f = quad.facet_set("xmax")
    assert f.shape[1] == 6 and np.array_equal(f[:, :3], lin.facet_set("xmax"))
    for m, (i, j) in enumerate([(0, 1), (1, 2), (2, 0)]):
        assert np.allclose(P[f[:, 3 + m]], 0.5 * (P[f[:, i]] + P[f[:, j]]))
    assert np.array_equal(quad.facets["xmax"], box(nx, ny, nz, (1.0, 2.0, 3.0), "tet10").facets["xmax"])


def test_to_quadratic_mapping_projects_midpoints():
    lin = rectangle(4, 4, size=(1.0, 1.0))
    bump = lambda X: X + np.column_stack([np.zeros(len(X)), 0.05 * np.sin(np.pi * X[:, 0])])  # noqa: E731
    quad = to_quadratic(lin, mapping=bump)
    mids = quad.points[lin.n_points:]
    ref = quad.points[quad.cells[:, 3:]].reshape(-1, 2)  # the midpoints, via cells
    assert mids.shape[0] == 16 + 16 + 8 + 8 + 8
    assert np.all(np.isin(ref, mids))
    top_mid = quad.facet_set("top")[:, 2]
    x = quad.points[top_mid, 0]
    assert np.allclose(quad.points[top_mid, 1], 1.0 + 0.05 * np.sin(np.pi * x))
    with pytest.raises(MeshError):
        to_quadratic(quad)


# ------------------------------------------------------------------------------------------
# cylinders
# ------------------------------------------------------------------------------------------
def test_cylinder_volume_converges_faster_with_tet10():
    R, H = 1.3, 2.0
    exact = np.pi * R ** 2 * H
    err = {}
    for ct in ("tet4", "tet10"):
        m = cylinder(R, H, n_radial=3, n_axial=2, cell_type=ct)
        assert m.n_cells == 24 * 9 * 2
        assert_positive(m)
        err[ct] = abs(volume(m) - exact) / exact
    assert err["tet10"] < 1e-3
    assert err["tet10"] < 0.05 * err["tet4"]
    # O(h^4) for the quadratic geometry
    e2 = abs(volume(cylinder(R, H, 2, 1, "tet10")) - exact) / exact
    e4 = abs(volume(cylinder(R, H, 4, 1, "tet10")) - exact) / exact
    assert e2 / e4 > 10


@pytest.mark.parametrize("cell_type", ["tet4", "tet10"])
def test_cylinder_facets(cell_type):
    R, H = 0.7, 1.5
    m = cylinder(R, H, n_radial=2, n_axial=3, cell_type=cell_type)
    P = m.points
    side = m.facet_nodes("side")
    assert np.allclose(np.hypot(P[side, 0], P[side, 1]), R, atol=1e-12, rtol=0)
    assert np.all(np.hypot(P[:, 0], P[:, 1]) <= R * (1 + 1e-12))
    assert np.allclose(P[m.facet_nodes("bottom"), 2], 0.0, atol=1e-14)
    assert np.allclose(P[m.facet_nodes("top"), 2], H, atol=1e-14)
    assert_conforming(m, ["bottom", "top", "side"])
    # bottom/top are flat disks: facet-area sums equal the polygon (tet4) area
    if cell_type == "tet4":
        assert flux_of_x(m, ["bottom", "top", "side"]) == pytest.approx(3 * volume(m), rel=1e-12)


@pytest.mark.parametrize("cell_type", ["tet4", "tet10"])
def test_quarter_cylinder(cell_type):
    R, H = 2.0, 1.0
    m = quarter_cylinder(R, H, n_radial=3, n_axial=2, cell_type=cell_type)
    assert_positive(m)
    P = m.points
    assert np.all(P[:, :2] >= -1e-15)
    assert np.allclose(P[m.facet_nodes("x0"), 0], 0.0, atol=1e-14)
    assert np.allclose(P[m.facet_nodes("y0"), 1], 0.0, atol=1e-14)
    side = m.facet_nodes("side")
    assert np.allclose(np.hypot(P[side, 0], P[side, 1]), R, atol=1e-12, rtol=0)
    assert_conforming(m, ["x0", "y0", "bottom", "top", "side"])
    exact = 0.25 * np.pi * R ** 2 * H
    rel = abs(volume(m) - exact) / exact
    assert rel < (1e-3 if cell_type == "tet10" else 3e-2)


# ------------------------------------------------------------------------------------------
# layered annuli and tubes
# ------------------------------------------------------------------------------------------
def test_annulus_area_layers_and_halves():
    r0, th = 1.0, [0.3, 0.5]
    exact = np.pi * ((r0 + 0.8) ** 2 - r0 ** 2)
    err = {}
    for ct in ("tri3", "tri6"):
        m = split_left_right(annulus(r0, th, n_theta=24, n_per_layer=[2, 3], cell_type=ct,
                                     layer_names=["inner_layer", "outer_layer"]))
        assert_positive(m)
        g = element_geometry(m)
        cellvol = g.wdet.sum(axis=1)
        err[ct] = abs(cellvol.sum() - exact) / exact
        a_in = cellvol[m.region("inner_layer")].sum()
        assert a_in == pytest.approx(np.pi * (1.3 ** 2 - 1.0), rel=3e-2 if ct == "tri3" else 1e-4)
        for layer in ("inner_layer", "outer_layer"):
            left, right = m.region(f"{layer}_left"), m.region(f"{layer}_right")
            assert np.array_equal(np.sort(np.concatenate([left, right])), m.region(layer))
            cx = m.points[m.cells[:, :3]][:, :, 0].mean(axis=1)
            assert np.all(cx[left] < 0) and np.all(cx[right] >= 0)
        P = m.points
        assert np.allclose(np.hypot(*P[m.facet_nodes("inner")].T), r0, atol=1e-12, rtol=0)
        assert np.allclose(np.hypot(*P[m.facet_nodes("outer")].T), r0 + 0.8, atol=1e-12, rtol=0)
        assert set(m.facets) == {"inner", "outer"}
        assert_conforming(m, ["inner", "outer"])  # the periodic seam is welded
        assert len(np.unique(np.round(P, 12), axis=0)) == m.n_points
    assert err["tri6"] < 1e-4 and err["tri6"] < 0.01 * err["tri3"]


@pytest.mark.parametrize("cell_type", ["tri3", "tri6"])
def test_annulus_arc(cell_type):
    t0, t1 = 0.25 * np.pi, 0.75 * np.pi
    m = annulus(2.0, [0.5], n_theta=8, n_per_layer=2, theta_range=(t0, t1), cell_type=cell_type)
    assert_positive(m)
    P = m.points
    for name, t in (("start", t0), ("end", t1)):
        nodes = m.facet_nodes(name)
        ang = np.arctan2(P[nodes, 1], P[nodes, 0])
        assert np.allclose(ang, t, atol=1e-12)
    assert_conforming(m, ["inner", "outer", "start", "end"])
    exact = 0.5 * (t1 - t0) * (2.5 ** 2 - 2.0 ** 2)
    assert volume(m) == pytest.approx(exact, rel=1e-2 if cell_type == "tri3" else 1e-4)


@pytest.mark.parametrize("cell_type", ["tet4", "tet10"])
def test_tube(cell_type):
    m = split_left_right(tube(1.0, [0.2, 0.3], length=2.0, n_theta=12, n_per_layer=[1, 2], n_axial=2,
                              cell_type=cell_type))
    assert_positive(m)
    assert set(m.regions) == {"layer0", "layer1", "layer0_left", "layer0_right", "layer1_left",
                              "layer1_right"}
    P = m.points
    assert np.allclose(np.hypot(P[m.facet_nodes("inner"), 0], P[m.facet_nodes("inner"), 1]), 1.0)
    assert np.allclose(np.hypot(P[m.facet_nodes("outer"), 0], P[m.facet_nodes("outer"), 1]), 1.5)
    assert np.allclose(P[m.facet_nodes("top"), 2], 2.0)
    assert_conforming(m, ["inner", "outer", "bottom", "top"])
    exact = np.pi * (1.5 ** 2 - 1.0) * 2.0
    assert volume(m) == pytest.approx(exact, rel=5e-2 if cell_type == "tet4" else 1e-3)
    half = tube(1.0, [0.5], 1.0, 6, 1, 1, theta_range=(0.0, np.pi), cell_type=cell_type)
    assert_conforming(half, ["inner", "outer", "bottom", "top", "start", "end"])
    assert np.allclose(P[m.facet_nodes("bottom"), 2], 0.0)


def test_generator_argument_errors():
    with pytest.raises(ValueError):
        box(0, 1, 1)
    with pytest.raises(ValueError):
        rectangle(2, 2, cell_type="tet4")
    with pytest.raises(ValueError):
        annulus(1.0, [0.5, 0.5], 8, [1, 2, 3])
    with pytest.raises(ValueError):
        annulus(1.0, [0.5], 8, 1, theta_range=(0.0, 7.0))
    with pytest.raises(ValueError):
        cylinder(radius=-1.0)


# ------------------------------------------------------------------------------------------
# named sets
# ------------------------------------------------------------------------------------------
def test_unknown_names_raise_region_error():
    m = split_left_right(annulus(1.0, [0.5], 8, 1))
    assert len(m.region("all")) == m.n_cells
    with pytest.raises(RegionError, match="layer0"):
        m.region("nope")
    with pytest.raises(RegionError, match="inner"):
        m.facet_set("nope")


# ------------------------------------------------------------------------------------------
# check_mesh
# ------------------------------------------------------------------------------------------
def _with(mesh, points=None, cells=None, facets=None):
    return Mesh(mesh.points if points is None else points, mesh.cells if cells is None else cells,
                mesh.cell_type, mesh.regions, mesh.facets if facets is None else facets)


@pytest.mark.parametrize("cell_type", ["tri3", "tri6", "tet4", "tet10"])
def test_orient_cells_repairs_inverted_cells(cell_type):
    m = annulus(1.0, [0.5], 8, 2, cell_type=cell_type) if cell_type.startswith("tri") \
        else tube(1.0, [0.5], 1.0, 6, 1, 1, cell_type=cell_type)
    perm = {"tri3": [0, 2, 1], "tri6": [0, 2, 1, 5, 4, 3], "tet4": [0, 2, 1, 3],
            "tet10": [0, 2, 1, 3, 6, 5, 4, 7, 9, 8]}[cell_type]
    cells = m.cells.copy()
    cells[::3] = cells[::3][:, perm]  # flip every third cell, midpoints consistently
    bad = _with(m, cells=cells)
    with pytest.raises(MeshError, match="cell 0 is inverted"):
        check_mesh(bad)
    fixed = orient_cells(bad)
    assert np.array_equal(fixed.cells, m.cells)
    check_mesh(fixed)


def test_check_mesh_summary():
    s = check_mesh(box(2, 2, 2, size=(2.0, 1.0, 1.0)))
    assert s["n_points"] == 27 and s["n_cells"] == 48
    assert s["volume"] == pytest.approx(2.0)
    assert s["min_cell_volume"] == pytest.approx(2.0 / 48) and 0 < s["min_quality"] <= 1


@pytest.mark.parametrize("cell_type", ["tet4", "tri3", "tri6"])
def test_check_mesh_inverted_cell(cell_type):
    m = box(2, 2, 2, cell_type=cell_type) if cell_type == "tet4" else unit_square(3, cell_type)
    cells = m.cells.copy()
    cells[3, [0, 1]] = cells[3, [1, 0]]
    if cell_type == "tri6":  # a consistent swap keeps the midpoints of the same edges
        cells[3, [4, 5]] = cells[3, [5, 4]]
    with pytest.raises(MeshError, match=r"cell 3 is inverted"):
        check_mesh(_with(m, cells=cells))


def test_check_mesh_zero_volume():
    m = unit_square(2)
    P = m.points.copy()
    a, b, c = m.cells[5]
    P[c] = 0.5 * (P[a] + P[b])  # flatten cell 5 (and distort its neighbours)
    with pytest.raises(MeshError, match=r"degenerate|inverted"):
        check_mesh(_with(m, points=P))
    # an exactly flat cell is reported as degenerate
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    flat = Mesh(pts, np.array([[0, 1, 3], [0, 1, 2]]), "tri3")
    with pytest.raises(MeshError, match=r"cell 1 is degenerate"):
        check_mesh(flat)


def test_check_mesh_nan_unreferenced_out_of_range():
    m = box(1, 1, 1)
    P = m.points.copy()
    P[5, 1] = np.nan
    with pytest.raises(MeshError, match=r"point 5"):
        check_mesh(_with(m, points=P))
    extra = np.vstack([m.points, [[3.0, 3.0, 3.0], [4.0, 4.0, 4.0]]])
    with pytest.raises(MeshError, match=r"unreferenced point\(s\) 8, 9.*singular"):
        check_mesh(_with(m, points=extra))
    cells = m.cells.copy()
    cells[2, 1] = 99
    with pytest.raises(MeshError, match=r"cell 2 .*outside"):
        check_mesh(_with(m, cells=cells))
    cells = m.cells.copy()
    cells[4, 0] = -1
    with pytest.raises(MeshError, match=r"cell 4"):
        check_mesh(_with(m, cells=cells))
    cells = m.cells.copy()
    cells[1, 2] = cells[1, 0]
    with pytest.raises(MeshError, match=r"cell 1 repeats a node"):
        check_mesh(_with(m, cells=cells))
    with pytest.raises(MeshError, match=r"facet 0 of set 'bad'"):
        check_mesh(_with(m, facets={"bad": np.array([[0, 1, 42]])}))


def test_check_mesh_quadratic_vertex_inversion():
    m = unit_square(2, "tri6")
    P = m.points.copy()
    c = m.cells[0]
    P[c[3]] = P[c[2]] + 0.9 * (P[c[2]] - 0.5 * (P[c[0]] + P[c[1]]))  # midpoint 01 pushed past vertex 2
    with pytest.raises(MeshError, match=r"cell 0"):
        check_mesh(_with(m, points=P))


# ------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------
def assert_same(a, b):
    assert a.cell_type == b.cell_type and a.units == b.units
    assert a.points.shape == b.points.shape and np.array_equal(a.points, b.points)
    assert np.array_equal(a.cells, b.cells)
    assert list(a.regions) == list(b.regions)
    for k in a.regions:
        assert np.array_equal(np.asarray(a.regions[k]), np.asarray(b.regions[k])), k
    assert list(a.facets) == list(b.facets)
    for k in a.facets:
        assert np.array_equal(np.asarray(a.facets[k]), np.asarray(b.facets[k])), k


@pytest.mark.parametrize("ext", ["vtu", "xdmf", "vtk"])
@pytest.mark.parametrize("kind", ["tri6", "tet10"])
def test_io_round_trip(tmp_path, ext, kind):
    if kind == "tri6":
        m = split_left_right(annulus(1.0, [0.2, 0.3], 12, [1, 2], theta_range=(0.1, 2.0), cell_type="tri6"))
    else:
        m = split_left_right(tube(1.0, [0.2, 0.3], 1.0, 8, [1, 1], 2, cell_type="tet10"))
    m = Mesh(m.points, m.cells, m.cell_type, {**m.regions, "empty": np.zeros(0, np.int64)},
             {**m.facets, "none": np.zeros((0, m.facets["inner"].shape[1]), np.int64)}, units="um")
    path = tmp_path / f"mesh.{ext}"
    assert write_mesh(path, m) == path
    assert sorted(os.listdir(tmp_path)) == [path.name]  # atomic: no temp file left behind
    assert_same(read_mesh(path), m)
    write_mesh(path, m)  # overwrite in place
    assert_same(read_mesh(path), m)


def test_io_tri3_points_are_2d(tmp_path):
    m = unit_square(3)
    write_mesh(tmp_path / "sq.vtu", m)
    r = read_mesh(tmp_path / "sq.vtu")
    assert r.points.shape == (16, 2)
    assert_same(r, m)


def test_read_gmsh_physical_groups(tmp_path):
    b = box(2, 2, 2, cell_type="tet10")
    phys = np.where(np.arange(b.n_cells) < 10, 1, 2)
    pts = np.vstack([b.points, [[9.0, 9.0, 9.0]]])  # a geometry point no cell uses
    nz, nx = len(b.facets["zmin"]), len(b.facets["xmax"])
    tags = [phys, np.full(nz, 3), np.full(nx, 4), np.array([9])]
    mm = meshio.Mesh(pts, [("tetra10", b.cells), ("triangle6", b.facets["zmin"]),
                           ("triangle6", b.facets["xmax"]), ("vertex", np.array([[len(pts) - 1]]))],
                     cell_data={"gmsh:physical": tags, "gmsh:geometrical": tags},
                     field_data={"core": np.array([1, 3]), "shell": np.array([2, 3]),
                                 "bottom": np.array([3, 2])})
    meshio.write(tmp_path / "g.msh", mm, file_format="gmsh22", binary=False)
    r = read_mesh(tmp_path / "g.msh")
    assert r.cell_type == "tet10" and r.n_points == b.n_points
    assert np.array_equal(r.points, b.points) and np.array_equal(r.cells, b.cells)
    assert np.array_equal(r.region("core"), np.arange(10))
    assert len(r.region("shell")) == b.n_cells - 10
    assert np.array_equal(r.facet_set("bottom"), b.facets["zmin"])
    assert np.array_equal(r.facet_set("physical4"), b.facets["xmax"])
    check_mesh(r)


def test_io_errors(tmp_path):
    with pytest.raises(MeshError, match="does not exist"):
        read_mesh(tmp_path / "missing.vtu")
    with pytest.raises(MeshError, match="extension"):
        write_mesh(tmp_path / "m.stl", unit_square(1))


def test_merge_points_groups_chains_and_keeps_first_appearance():
    from jaxmorph.mesh import merge_points

    # 0 ~ 3 ~ 5 form a chain (each within tol of the next, 0 and 5 farther apart), 2 ~ 4
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0.6e-3, 0, 0], [2, 0.5e-3, 0], [1.2e-3, 0, 0]])
    inverse, first = merge_points(pts, 1e-3)
    assert first.tolist() == [0, 1, 2]
    assert inverse.tolist() == [0, 1, 2, 0, 2, 0]
    assert np.array_equal(pts[first][inverse][[0, 3, 5]], np.zeros((3, 3)))


def test_topology_defects_are_refused_by_name():
    """Defects that volumes and Jacobians do not show: a duplicated cell, a facet of three cells,
    a quadratic edge with two midpoint nodes (a seam that is cut)."""
    from jaxmorph.mesh import Mesh, box, check_mesh, rectangle

    m = box(2, 2, 2, cell_type="tet10")
    with pytest.raises(MeshError, match="same vertices .* a duplicated cell"):
        check_mesh(Mesh(m.points, np.vstack([m.cells, m.cells[3:4]]), m.cell_type))
    c = np.array(m.cells).copy()
    pts = np.vstack([m.points, m.points[c[0, 4]]])
    c[0, 4] = len(pts) - 1  # cell 0's midpoint of its edge 12 becomes a node of its own
    with pytest.raises(MeshError, match="midpoint node .* do not conform"):
        check_mesh(Mesh(pts, c, m.cell_type))
    r = rectangle(2, 2, (1.0, 1.0), "tri3")
    cells = np.asarray(r.cells)
    # a third triangle on an interior edge of two others, positively oriented
    e = next((a, b) for a, b in [(int(x), int(y)) for x, y in cells[:, [0, 1]]]
             if sum(set((a, b)) <= set(row.tolist()) for row in cells) == 2)
    far = [i for i in range(len(r.points)) if i not in e and i not in np.concatenate(
        [row for row in cells if set(e) <= set(row.tolist())])][0]
    tri = np.array([e[0], e[1], far])
    x = np.asarray(r.points)[tri]
    if np.cross(x[1] - x[0], x[2] - x[0]) < 0:
        tri = tri[[0, 2, 1]]
    with pytest.raises(MeshError, match="shared by 3 cells"):
        check_mesh(Mesh(r.points, np.vstack([cells, tri]), "tri3"))
