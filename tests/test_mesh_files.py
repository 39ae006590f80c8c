"""Bad and foreign mesh files: every problem is a MeshError naming the file, tags become sets,
FEniCSx/HDF5 XDMF reads with its meshtags, and coincident nodes are reported and merged."""

from __future__ import annotations

import os
import re
import warnings

import h5py
import meshio
import numpy as np
import pytest

import jaxmorph  # noqa: F401  (float64)
from jaxmorph.errors import MeshError, MeshWarning
from jaxmorph.mesh import (Mesh, box, cell_quality, check_mesh, merge_coincident_nodes, read_mesh,
                           rectangle, tube, unit_square, write_mesh)
from jaxmorph.scenarios.stomach.geometry import split_left_right


def named(path) -> str:
    """Regex: the message starts by naming the file."""
    return "^" + re.escape(f"mesh file {path}:")


def same(a: Mesh, b: Mesh):
    assert a.cell_type == b.cell_type and a.units == b.units
    assert np.array_equal(a.points, b.points) and np.array_equal(a.cells, b.cells)
    assert list(a.regions) == list(b.regions) and list(a.facets) == list(b.facets)
    for k in a.regions:
        assert np.array_equal(a.regions[k], b.regions[k]), k
    for k in a.facets:
        assert np.array_equal(a.facets[k], b.facets[k]), k


def tri_vtu(path, cell_data=None, binary=False, pts=None, cells=None):
    """Two triangles on the unit square, written by meshio."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]) if pts is None else pts
    cells = np.array([[0, 1, 2], [1, 3, 2]]) if cells is None else cells
    meshio.write(path, meshio.Mesh(pts, [("triangle", cells)], cell_data=cell_data or {}),
                 binary=binary)
    return path


# ------------------------------------------------------------------------------------------
# files meshio cannot read: never SystemExit, always a MeshError naming the file
# ------------------------------------------------------------------------------------------
def test_meshio_read_ends_the_interpreter_on_a_text_file_read_mesh_does_not(tmp_path):
    p = tmp_path / "notes.vtu"
    p.write_text("these are my notes, not a mesh\n")
    with pytest.raises(SystemExit):  # the hazard: meshio.read calls sys.exit(1)
        meshio.read(p)
    with pytest.raises(MeshError, match=named(p) + r" not a valid VTU file \(truncated or malformed XML"):
        read_mesh(p)


def test_empty_vtu(tmp_path):
    p = tmp_path / "out.vtu"
    p.write_bytes(b"")
    with pytest.raises(MeshError, match=named(p) + r" not a valid VTU file \(empty\)$"):
        read_mesh(p)


@pytest.mark.parametrize("ext", ["vtu", "xdmf"])
def test_truncated_file(tmp_path, ext):
    p = tmp_path / f"m.{ext}"
    write_mesh(p, box(2, 2, 2))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    kind = ext.upper()
    with pytest.raises(MeshError, match=named(p) + f" not a valid {kind} file \\(truncated or malformed XML"):
        read_mesh(p)


@pytest.mark.parametrize("ext", ["vtk", "msh"])
def test_garbage_in_other_formats(tmp_path, ext):
    p = tmp_path / f"m.{ext}"
    p.write_text("garbage\n" * 5)
    with pytest.raises(MeshError, match=named(p) + " not a valid"):
        read_mesh(p)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(MeshError, match=named(tmp_path / "nope.xdmf") + " does not exist"):
        read_mesh(tmp_path / "nope.xdmf")
    d = tmp_path / "dir.vtu"
    d.mkdir()
    with pytest.raises(MeshError, match=named(d) + " is a folder, not a regular file"):
        read_mesh(d)


# ------------------------------------------------------------------------------------------
# inconsistent content
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("binary", [False, True])
def test_vtu_declared_point_count_differs_from_data(tmp_path, binary):
    p = tri_vtu(tmp_path / "m.vtu", binary=binary)
    p.write_text(p.read_text().replace('NumberOfPoints="4"', 'NumberOfPoints="5"'))
    with pytest.raises(MeshError, match=named(p) + r" DataArray 'Points' in <Points> holds 12 values, "
                       r"but the Piece declares NumberOfPoints=5 \(15 values\)"):
        read_mesh(p)


def test_vtu_cell_data_longer_than_the_cells(tmp_path):
    # meshio silently keeps the first values of a too long cell-data array
    p = tri_vtu(tmp_path / "m.vtu", {"cell_tags": [np.array([1, 2])]})
    p.write_text(re.sub(r'(Name="cell_tags"[^>]*>\s*)', r"\g<1>7\n", p.read_text()))
    with pytest.raises(MeshError, match=named(p) + r" DataArray 'cell_tags' in <CellData> holds 3 values.*"
                       r"NumberOfCells=2"):
        read_mesh(p)


def test_vtu_node_index_out_of_range(tmp_path):
    p = tri_vtu(tmp_path / "m.vtu", cells=np.array([[0, 1, 2], [1, 7, 2]]))
    with pytest.raises(MeshError, match=named(p) + r" triangle block 0: row 1 has node indices "
                       r"\[1, 7, 2\] outside \[0, 4\)"):
        read_mesh(p)


def test_nan_coordinate_in_a_file(tmp_path):
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, np.nan, 0.0]])
    p = tri_vtu(tmp_path / "m.vtu", pts=pts)
    with pytest.raises(MeshError, match=named(p) + r" point 3 has a non-finite coordinate"):
        read_mesh(p)


def xdmf_text(dims_geo='Dimensions="4 3"', geo="0 0 0 1 0 0 0 1 0 1 1 0"):
    return f"""<?xml version="1.0"?>
<Xdmf Version="3.0"><Domain><Grid Name="mesh" GridType="Uniform">
<Topology TopologyType="Triangle" NumberOfElements="2" NodesPerElement="3">
<DataItem Dimensions="2 3" DataType="Int" Format="XML">0 1 2 1 3 2</DataItem></Topology>
<Geometry GeometryType="XYZ"><DataItem {dims_geo} Format="XML">{geo}</DataItem></Geometry>
</Grid></Domain></Xdmf>"""


def test_plain_xdmf_reads(tmp_path):
    p = tmp_path / "m.xdmf"
    p.write_text(xdmf_text())
    m = read_mesh(p)
    assert m.cell_type == "tri3" and m.points.shape == (4, 2) and m.cells.tolist() == [[0, 1, 2], [1, 3, 2]]


def test_xdmf_without_dimensions(tmp_path):
    p = tmp_path / "m.xdmf"
    p.write_text(xdmf_text(dims_geo=""))
    with pytest.raises(MeshError, match=named(p) + " DataItem of Geometry in grid 'mesh' has no Dimensions"):
        read_mesh(p)


def test_xdmf_declared_size_differs_from_inline_data(tmp_path):
    p = tmp_path / "m.xdmf"
    p.write_text(xdmf_text(geo="0 0 0 1 0 0 0 1 0 1 1"))
    with pytest.raises(MeshError, match=named(p) + ' DataItem of Geometry in grid \'mesh\' declares '
                       r'Dimensions "4 3" \(12 values\) but holds 11'):
        read_mesh(p)


def test_xdmf_hdf5_dataset_size_differs_and_missing_h5(tmp_path):
    p = tmp_path / "m.xdmf"
    write_mesh(p, unit_square(2, size=(2.0, 1.0)), hdf5=True)
    h5 = tmp_path / "m.h5"
    with h5py.File(h5, "a") as f:  # the region_id attribute (data2) loses a value
        v = f["data2"][()]
        del f["data2"]
        f["data2"] = v[:-1]
    with pytest.raises(MeshError, match=named(p) + " DataItem of Attribute 'region_id' in grid 'mesh' "
                       r'declares Dimensions "8" \(8 values\) but holds 7'):
        read_mesh(p)
    h5.unlink()
    with pytest.raises(MeshError, match=named(p) + f" DataItem of .* refers to {re.escape(str(h5))}, "
                       "which does not exist"):
        read_mesh(p)


def test_xdmf_grids_with_different_geometries(tmp_path):
    p = tmp_path / "m.xdmf"
    grid = re.search(r"<Grid.*</Grid>", xdmf_text(), re.S).group(0)
    other = grid.replace('Name="mesh"', 'Name="moved"').replace("1 1 0<", "1 2 0<")
    p.write_text(xdmf_text().replace(grid, grid + other))
    with pytest.raises(MeshError, match=named(p) + " grid 'moved' has another geometry than grid 'mesh'"):
        read_mesh(p)


# ------------------------------------------------------------------------------------------
# integer tags from other tools
# ------------------------------------------------------------------------------------------
def square_with_lines(tmp_path, name, tri_tags, line_tags, ext="vtu", dtype=np.int64):
    m = unit_square(2)
    lines = np.concatenate([m.facets["bottom"], m.facets["top"]])
    p = tmp_path / f"m.{ext}"
    mm = meshio.Mesh(np.column_stack([m.points, np.zeros(m.n_points)]),
                     [("triangle", m.cells), ("line", lines)],
                     cell_data={name: [np.asarray(tri_tags, dtype), np.asarray(line_tags, dtype)]})
    meshio.write(p, mm)
    return p, m


@pytest.mark.parametrize("name,ext", [("cell_tags", "vtu"), ("medit:ref", "vtu"),
                                      ("CellEntityIds", "vtk"), ("material", "vtu")])
def test_integer_cell_tags_become_regions_and_facet_sets(tmp_path, name, ext):
    tri = np.where(np.arange(8) < 3, 1, 2)
    p, m = square_with_lines(tmp_path, name, tri, [5, 5, 6, 6], ext=ext)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every tag maps: no warning
        r = read_mesh(p)
    assert list(r.regions) == [f"{name}1", f"{name}2"]
    assert r.region(f"{name}1").tolist() == [0, 1, 2] and r.region(f"{name}2").tolist() == [3, 4, 5, 6, 7]
    assert np.array_equal(r.facet_set(f"{name}5"), m.facets["bottom"])
    assert np.array_equal(r.facet_set(f"{name}6"), m.facets["top"])


def test_float_tags_of_a_known_name_and_zero_means_untagged(tmp_path):
    p, m = square_with_lines(tmp_path, "CellEntityIds", [0, 0, 3, 3, 3, 3, 0, 0], [0, 0, 0, 0],
                             dtype=np.float64)
    r = read_mesh(p)
    assert list(r.regions) == ["CellEntityIds3"] and r.region("CellEntityIds3").tolist() == [2, 3, 4, 5]
    assert r.facets == {}


def test_gmsh_geometrical_is_not_a_region(tmp_path):
    m = unit_square(2)
    p = tmp_path / "g.msh"
    mm = meshio.Mesh(np.column_stack([m.points, np.zeros(m.n_points)]), [("triangle", m.cells)],
                     cell_data={"gmsh:physical": [np.full(8, 4)], "gmsh:geometrical": [np.arange(1, 9)]},
                     field_data={"tissue": np.array([4, 2])})
    meshio.write(p, mm, file_format="gmsh22", binary=False)
    r = read_mesh(p)
    assert list(r.regions) == ["tissue"] and len(r.region("tissue")) == 8


def test_unmappable_tags_warn_naming_file_and_array(tmp_path):
    m = unit_square(2)
    p = tmp_path / "v.vtu"
    mm = meshio.Mesh(np.column_stack([m.points, np.zeros(m.n_points)]),
                     [("triangle", m.cells), ("vertex", np.array([[0], [4]]))],
                     cell_data={"cell_tags": [np.full(8, 1), np.array([7, 8])]})
    meshio.write(p, mm)
    with pytest.warns(MeshWarning, match=named(p) + r" cell data 'cell_tags' tags cells that are neither "
                      r"tri3 cells nor line2 facets \(\{'vertex': \[7, 8\]\}"):
        r = read_mesh(p)
    assert list(r.regions) == ["cell_tags1"]  # what could be mapped still is


def test_tags_with_fractions_and_per_cell_ids_warn(tmp_path):
    p, _ = square_with_lines(tmp_path, "medit:ref", np.linspace(0.5, 2, 8), [1.0] * 4, dtype=np.float64)
    with pytest.warns(MeshWarning, match=named(p) + " cell data 'medit:ref' has non-integer values"):
        assert read_mesh(p).regions == {}
    b = box(6, 6, 6)  # 1296 cells, one id each
    q = tmp_path / "ids.vtu"
    meshio.write(q, meshio.Mesh(b.points, [("tetra", b.cells)],
                                cell_data={"vtkOriginalCellIds": [np.arange(1, b.n_cells + 1)]}))
    with pytest.warns(MeshWarning, match=named(q) + " integer cell data 'vtkOriginalCellIds' has 1296 distinct"):
        assert read_mesh(q).regions == {}


# ------------------------------------------------------------------------------------------
# XDMF with HDF5: jaxmorph round trip and a FEniCSx (dolfinx) file with meshtags
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["tri6", "tet10"])
def test_hdf5_xdmf_round_trip_with_regions(tmp_path, kind):
    if kind == "tri6":
        m = rectangle(4, 3, size=(2.0, 1.0), cell_type="tri6")
        m = Mesh(m.points, m.cells, "tri6", {"left": np.arange(0, 12), "odd": np.arange(1, 24, 2)},
                 m.facets, units="um")
    else:
        m = split_left_right(tube(1.0, [0.2, 0.3], 1.0, 8, [1, 1], 2, cell_type="tet10"))
    p = tmp_path / "mesh.xdmf"
    write_mesh(p, m, hdf5=True)
    assert sorted(os.listdir(tmp_path)) == ["mesh.h5", "mesh.xdmf"]  # no temporary folder left
    text = p.read_text()
    assert "mesh.h5:/data0" in text and ".tmp" not in text and tmp_path.name not in text
    same(read_mesh(p), m)
    moved = m.with_points(m.points * 2.0)
    write_mesh(p, moved, hdf5=True)  # over the old pair
    assert sorted(os.listdir(tmp_path)) == ["mesh.h5", "mesh.xdmf"]
    same(read_mesh(p), moved)


def test_hdf5_needs_xdmf():
    with pytest.raises(MeshError, match="hdf5=True needs an .xdmf path"):
        write_mesh("m.vtu", unit_square(1), hdf5=True)


FENICSX = """<?xml version="1.0"?>
<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>
<Xdmf Version="3.0" xmlns:xi="https://www.w3.org/2001/XInclude">
  <Domain>
    <Grid Name="mesh" GridType="Uniform">
      <Topology TopologyType="Tetrahedron" NumberOfElements="{E}" NodesPerElement="4">
        <DataItem Dimensions="{E} 4" NumberType="Int" Format="HDF">fx.h5:/Mesh/mesh/topology</DataItem>
      </Topology>
      <Geometry GeometryType="XYZ">
        <DataItem Dimensions="{N} 3" Format="HDF">fx.h5:/Mesh/mesh/geometry</DataItem>
      </Geometry>
    </Grid>
    <Grid Name="cell_tags" GridType="Uniform">
      <xi:include xpointer="xpointer(/Xdmf/Domain/Grid[@GridType='Uniform'][1]/Geometry)" />
      <Topology TopologyType="Tetrahedron" NumberOfElements="{C}" NodesPerElement="4">
        <DataItem Dimensions="{C} 4" NumberType="Int" Format="HDF">fx.h5:/MeshTags/cell_tags/topology</DataItem>
      </Topology>
      <Attribute Name="cell_tags" AttributeType="Scalar" Center="Cell">
        <DataItem Dimensions="{C} 1" Format="HDF">fx.h5:/MeshTags/cell_tags/Values</DataItem>
      </Attribute>
    </Grid>
    <Grid Name="facet_tags" GridType="Uniform">
      <xi:include xpointer="xpointer(/Xdmf/Domain/Grid[@Name='mesh']/Geometry)" />
      <Topology TopologyType="Triangle" NumberOfElements="{F}" NodesPerElement="3">
        <DataItem Dimensions="{F} 3" NumberType="Int" Format="HDF">fx.h5:/MeshTags/facet_tags/topology</DataItem>
      </Topology>
      <Attribute Name="facet_tags" AttributeType="Scalar" Center="Cell">
        <DataItem Dimensions="{F} 1" Format="HDF">fx.h5:/MeshTags/facet_tags/Values</DataItem>
      </Attribute>
    </Grid>
  </Domain>
</Xdmf>
"""


def test_fenicsx_xdmf_with_meshtags(tmp_path):
    b = box(2, 2, 1)
    tagged = np.arange(0, b.n_cells, 2)  # dolfinx lists tagged entities only, in any node order
    values = np.where(tagged < 12, 0, 7).astype(np.int32)  # 0 is a tag value like any other here
    fac = np.concatenate([b.facets["zmin"], b.facets["xmax"]])
    fval = np.array([1] * len(b.facets["zmin"]) + [2] * len(b.facets["xmax"]), np.int32)
    with h5py.File(tmp_path / "fx.h5", "w") as f:
        f["Mesh/mesh/topology"] = b.cells.astype(np.int32)
        f["Mesh/mesh/geometry"] = b.points
        f["MeshTags/cell_tags/topology"] = b.cells[tagged][:, [2, 0, 3, 1]].astype(np.int32)
        f["MeshTags/cell_tags/Values"] = values
        f["MeshTags/facet_tags/topology"] = fac.astype(np.int32)
        f["MeshTags/facet_tags/Values"] = fval
    p = tmp_path / "fx.xdmf"
    p.write_text(FENICSX.format(E=b.n_cells, N=b.n_points, C=len(tagged), F=len(fac)))
    r = read_mesh(p)
    assert np.array_equal(r.points, b.points) and np.array_equal(r.cells, b.cells)
    assert sorted(r.regions) == ["cell_tags0", "cell_tags7"]
    assert r.region("cell_tags0").tolist() == tagged[tagged < 12].tolist()
    assert r.region("cell_tags7").tolist() == tagged[tagged >= 12].tolist()
    assert np.array_equal(r.facet_set("facet_tags1"), b.facets["zmin"])
    assert np.array_equal(r.facet_set("facet_tags2"), b.facets["xmax"])
    check_mesh(r)
    # a tag row that is no cell of the mesh is an inconsistent file
    with h5py.File(tmp_path / "fx.h5", "a") as f:
        t = f["MeshTags/cell_tags/topology"][()]
        t[0] = [0, 1, 2, b.n_points - 1]
        f["MeshTags/cell_tags/topology"][...] = t
    with pytest.raises(MeshError, match=named(p) + r" 1 cells of tag set 'cell_tags0' are not cells of the mesh"):
        read_mesh(p)


def test_xdmf_of_the_earlier_jaxmorph_layout_still_reads(tmp_path):
    # a Collection grid, a Domain-level points DataItem referenced by every grid, and units
    p = tmp_path / "old.xdmf"
    p.write_text("""<?xml version='1.0' encoding='utf-8'?>
<Xdmf Version="3.0"><Domain>
<DataItem Dimensions="4 3" NumberType="Float" Precision="8" Format="XML" Name="points">
0 0 0 1 0 0 0 1 0 1 1 0</DataItem>
<Grid Name="mesh" GridType="Collection" CollectionType="Spatial">
<Grid Name="cells" GridType="Uniform">
<Topology TopologyType="Triangle" NumberOfElements="2" NodesPerElement="3">
<DataItem Dimensions="2 3" NumberType="Int" Precision="8" Format="XML">0 1 2 1 3 2</DataItem></Topology>
<Geometry GeometryType="XYZ"><DataItem Reference="XML">/Xdmf/Domain/DataItem[@Name="points"]</DataItem></Geometry>
<Attribute Name="region:upper" AttributeType="Scalar" Center="Cell">
<DataItem Dimensions="2" NumberType="Int" Precision="8" Format="XML">0 1</DataItem></Attribute></Grid>
<Grid Name="facet:bottom" GridType="Uniform">
<Topology TopologyType="Polyline" NumberOfElements="1" NodesPerElement="2">
<DataItem Dimensions="1 2" NumberType="Int" Precision="8" Format="XML">0 1</DataItem></Topology>
<Geometry GeometryType="XYZ"><DataItem Reference="XML">/Xdmf/Domain/DataItem[@Name="points"]</DataItem></Geometry>
</Grid></Grid>
<Information Name="units" Value="um" /></Domain></Xdmf>""")
    r = read_mesh(p)
    assert r.units == "um" and r.regions["upper"].tolist() == [1]
    assert r.facet_set("bottom").tolist() == [[0, 1]] and r.cells.tolist() == [[0, 1, 2], [1, 3, 2]]


# ------------------------------------------------------------------------------------------
# quality: huge coordinates, coincident nodes
# ------------------------------------------------------------------------------------------
def test_coordinates_1e200(tmp_path):
    m = box(2, 2, 2)
    big = m.with_points(m.points * 1e200)
    with pytest.raises(MeshError, match=r"mesh coordinates reach 1e\+200 .*another length unit"):
        check_mesh(big)
    q = cell_quality(big)  # computed on normalised coordinates: finite and equal to the unit box's
    assert np.all(np.isfinite(q)) and np.allclose(q, cell_quality(m), rtol=1e-12)
    p = tmp_path / "big.vtu"
    write_mesh(p, big)
    assert np.array_equal(read_mesh(p).points, big.points)  # reading is fine; solving is not


def cracked_square():
    """unit_square(4) with the nodes on x = 0.5 duplicated for the cells right of it."""
    m = unit_square(4)
    on = np.nonzero(np.isclose(m.points[:, 0], 0.5))[0]  # 5 nodes
    right = m.points[m.cells].mean(axis=1)[:, 0] > 0.5
    dup = {int(n): m.n_points + k for k, n in enumerate(on)}
    cells = m.cells.copy()
    cells[right] = np.vectorize(lambda n: dup.get(int(n), n))(cells[right])
    facets = {k: np.vectorize(lambda n: dup.get(int(n), n))(f) if k == "right" else f
              for k, f in m.facets.items()}
    return m, Mesh(np.vstack([m.points, m.points[on]]), cells, "tri3", m.regions, facets)


def test_coincident_nodes_warn_and_merge():
    m, cracked = cracked_square()
    with pytest.warns(MeshWarning, match=r"5 node\(s\) coincide with another node .*hidden crack.*"
                      r"merge_coincident_nodes\(mesh"):
        info = check_mesh(cracked)
    assert info["n_points"] == 30  # the summary contract is unchanged
    merged = merge_coincident_nodes(cracked)
    assert merged.n_points == m.n_points and np.array_equal(merged.points, m.points)
    assert np.array_equal(merged.cells, m.cells)  # duplicates renumbered to the first copies
    for k in m.facets:
        assert np.array_equal(merged.facets[k], m.facets[k])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_mesh(merged)
    with pytest.raises(MeshError, match=r"merging nodes closer than 0.3 collapses cell"):
        merge_coincident_nodes(m, tol=0.3)
    assert merge_coincident_nodes(m).n_points == m.n_points  # nothing to merge
