"""Mesh files: VTU/VTK/XDMF writing and reading, gmsh .msh, FEniCSx XDMF and other tools' files.

A jaxmorph file holds one cell block of the mesh's cell type and one per facet set (facet type);
cell data ``region:<name>`` (0/1 per cell; regions may overlap), ``region_id`` (a cell's last
region, -1 if none, for viewing), ``facet_set`` (the set's tag 1, 2, … on facet cells) and
``facet:<name>`` (0/1); field data ``facet:<name>`` = [tag, dim], ``region:<name>`` = [index,
dim] and ``units:<unit>``. XDMF holds the same in FEniCSx's layout: a grid ``mesh`` (cells,
geometry, ``region*`` attributes), one grid ``facet:<name>`` per set whose geometry is an
``xi:include`` of the mesh's, and ``<Information Name="units">``; data inline (17 digits) or,
with ``write_mesh(..., hdf5=True)``, in ``<stem>.h5`` beside it. meshio (with h5py) decodes each
grid; its own XDMF reader takes one grid per file and its "Mixed" topology cannot hold tri6/tet10
(meshio issue #568), so grids are split and merged here. A write/read round trip reproduces
points, cells, regions, facet sets (rows in order) and units exactly; writing is atomic.

Reading never ends the interpreter and never returns an inconsistent mesh: any failure of a
reader (meshio calls ``sys.exit`` on some bad files) is a MeshError naming the file and the
problem; declared sizes (VTU NumberOfPoints/NumberOfCells, XDMF Dimensions) are checked against
the data, node indices against the points, used coordinates for finiteness.

Tags from other tools: integer cell data give regions (mesh cells) and facet sets (facets), one
per value > 0 or named in field data: ``gmsh:physical`` → the physical name or ``physical<tag>``;
``cell_tags``, ``CellEntityIds``, ``medit:ref`` and other integer arrays → ``<array><value>``;
``gmsh:geometrical`` (entity ids) is not a tag. FEniCSx meshtags grids give ``<name><value>`` for
every listed value. Tags that cannot be mapped give a MeshWarning. Points no cell uses (gmsh
geometry points) are dropped and the indices renumbered.
"""

from __future__ import annotations

import base64
import os
import tempfile
import warnings
import xml.etree.ElementTree as ET
from io import StringIO
from pathlib import Path

import numpy as np

from jaxmorph.errors import MeshError, MeshWarning
from jaxmorph.mesh.mesh import CELL_TYPES, Mesh
from jaxmorph.mesh.topology import FROM_MESHIO, MESHIO_NAMES

__all__ = ["read_mesh", "write_mesh"]

_FACET_DIM = {"line2": 1, "line3": 1, "tri3": 2, "tri6": 2}
_NODES = {"line2": 2, "line3": 3, "tri3": 3, "tri6": 6, "tet4": 4, "tet10": 10}
_XDMF_TYPE = {"tri3": "Triangle", "tri6": "Triangle_6", "tet4": "Tetrahedron",
              "tet10": "Tetrahedron_10", "line2": "Polyline", "line3": "Edge_3"}
#: preference when a file holds several cell dimensions: the mesh is the highest one
_MAIN_ORDER = ["tet10", "tet4", "tri6", "tri3"]
_KIND = {"vtu": "VTU", "vtk": "VTK", "xdmf": "XDMF", "gmsh": "gmsh .msh"}
#: cell data that hold set tags whatever their dtype; other integer arrays are tried too
_KNOWN_TAGS = ("gmsh:physical", "cell_tags", "CellEntityIds", "medit:ref")
_NOT_TAGS = ("gmsh:geometrical",)  # where gmsh meshed a cell (entity id), not a physical group
_MAX_TAGS = 256  # more values in an array of another name: an id per cell, not set tags
_XI = "http://www.w3.org/2001/XInclude"
_MESH_GEOMETRY = "xpointer(/Xdmf/Domain/Grid[@Name='mesh']/Geometry)"


# ----------------------------------------------------------------------------------------------
# write
# ----------------------------------------------------------------------------------------------
def _fmt(path: Path) -> str:
    ext = path.suffix.lower()
    fmt = {".xdmf": "xdmf", ".xmf": "xdmf", ".vtu": "vtu", ".vtk": "vtk", ".msh": "gmsh"}.get(ext)
    if fmt is None:
        raise MeshError(f"unsupported mesh file extension {ext!r} for {path}; use .vtu, .vtk, "
                        f".xdmf (write/read) or .msh (read)")
    return fmt


def _layout(mesh: Mesh):
    """Blocks [(jaxmorph type, cells)], per-block cell data and field data of a jaxmorph file."""
    E = mesh.n_cells
    cells = np.asarray(mesh.cells, dtype=np.int64)
    blocks = [(mesh.cell_type, cells)]
    ftype = mesh.facet_type
    kf = _NODES[ftype]
    fdim = _FACET_DIM[ftype]
    field = {}
    tags = [np.zeros(E, dtype=np.int64)]
    for t, (name, fac) in enumerate(mesh.facets.items(), start=1):
        fac = np.asarray(fac, dtype=np.int64).reshape(-1, kf)
        field[f"facet:{name}"] = np.array([t, fdim])
        if fac.shape[0]:
            blocks.append((ftype, fac))
            tags.append(np.full(fac.shape[0], t, dtype=np.int64))
    sizes = [b[1].shape[0] for b in blocks]
    zeros = [np.zeros(n, dtype=np.int64) for n in sizes]
    data = {"region_id": [mesh.region_ids()] + [-np.ones(n, dtype=np.int64) for n in sizes[1:]],
            "facet_set": tags}
    for i, name in enumerate(mesh.regions):
        member = np.zeros(E, dtype=np.int64)
        member[np.asarray(mesh.regions[name], dtype=np.int64)] = 1
        data[f"region:{name}"] = [member] + zeros[1:]
        field[f"region:{name}"] = np.array([i, mesh.dim])
    # set names also as 0/1 arrays: meshio's VTU writer drops field data
    for t, name in enumerate(mesh.facets, start=1):
        data[f"facet:{name}"] = [(tg == t).astype(np.int64) for tg in tags]
    data[f"units:{mesh.units}"] = zeros
    field[f"units:{mesh.units}"] = np.array([0, 0])
    for name in list(mesh.regions) + list(mesh.facets):
        if not name or any(c in name for c in "<>&\"'\n"):
            raise MeshError(f"region/facet-set name {name!r} cannot be stored in a mesh file")
    return blocks, data, field


def _points3(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    return np.column_stack([p, np.zeros(p.shape[0])]) if p.shape[1] == 2 else p


def write_mesh(path, mesh: Mesh, *, hdf5: bool = False) -> Path:
    """Write ``mesh`` to ``path`` (.vtu, .vtk or .xdmf) atomically; returns the path.

    Regions, facet sets and units are stored as described in the module docstring. ``hdf5``
    (.xdmf only): keep the data in ``<stem>.h5`` beside the .xdmf, as FEniCSx does.
    """
    path = Path(path)
    fmt = _fmt(path)
    if fmt == "gmsh":
        raise MeshError("writing .msh is not supported (overlapping regions have no gmsh form); "
                        "write .vtu or .xdmf")
    if hdf5 and fmt != "xdmf":
        raise MeshError(f"hdf5=True needs an .xdmf path, got {path}")
    from jaxmorph.io.atomic import atomic_path  # at call time: jaxmorph.io imports the mesh package

    blocks, data, field = _layout(mesh)
    if hdf5:
        import h5py

        # The .xdmf names its .h5 by file name, so both are written under their final names in
        # a temporary folder beside the target and moved over the targets, the .h5 first. Only
        # a reader (or crash) between the two moves pairs the old .xdmf with the new .h5: a
        # changed size is then a MeshError naming the DataItem, equal sizes read the new data.
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.name}.") as tmp:
            tx, th = Path(tmp) / path.name, Path(tmp) / path.with_suffix(".h5").name
            with h5py.File(th, "w") as h5:
                _write_xdmf(tx, mesh, blocks, data, h5)
            os.replace(th, path.with_suffix(".h5"))
            os.replace(tx, path)
        return path
    with atomic_path(path, f".tmp{path.suffix}") as tmp:
        if fmt == "xdmf":
            _write_xdmf(tmp, mesh, blocks, data, None)
        else:
            import meshio

            m = meshio.Mesh(_points3(mesh.points), [(MESHIO_NAMES[t], c) for t, c in blocks],
                            cell_data=data, field_data=field)
            meshio.write(tmp, m, file_format=fmt)
    return path


def _write_xdmf(filename, mesh: Mesh, blocks, data, h5):
    """FEniCSx's layout (module docstring); data inline, or in the open h5py file ``h5``."""
    root = ET.Element("Xdmf", {"Version": "3.0", "xmlns:xi": _XI})
    domain = ET.SubElement(root, "Domain")

    def item(parent, a):
        a = np.ascontiguousarray(a)
        flt = a.dtype.kind == "f"
        el = ET.SubElement(parent, "DataItem", Dimensions=" ".join(str(d) for d in a.shape),
                           DataType="Float" if flt else "Int", Precision="8",
                           Format="XML" if h5 is None else "HDF")
        if h5 is not None:
            key = f"data{len(h5)}"
            h5.create_dataset(key, data=a)
            el.text = f"{Path(h5.filename).name}:/{key}"
        elif a.size:
            s = StringIO()
            np.savetxt(s, a.reshape(a.shape[0], -1), fmt="%.17g" if flt else "%d")  # 17: exact
            el.text = "\n" + s.getvalue()

    def grid(name, ctype, cells):
        g = ET.SubElement(domain, "Grid", Name=name, GridType="Uniform")
        if name != "mesh":
            ET.SubElement(g, "xi:include", xpointer=_MESH_GEOMETRY)
        topo = ET.SubElement(g, "Topology", TopologyType=_XDMF_TYPE[ctype],
                             NumberOfElements=str(cells.shape[0]), NodesPerElement=str(cells.shape[1]))
        item(topo, cells)
        return g

    g = grid("mesh", mesh.cell_type, blocks[0][1])
    item(ET.SubElement(g, "Geometry", GeometryType="XYZ"), _points3(mesh.points))
    for name, arrays in data.items():
        if name.startswith("region"):  # region:<name> memberships and region_id
            item(ET.SubElement(g, "Attribute", Name=name, AttributeType="Scalar", Center="Cell"), arrays[0])
    kf = _NODES[mesh.facet_type]
    for name, fac in mesh.facets.items():
        grid(f"facet:{name}", mesh.facet_type, np.asarray(fac, dtype=np.int64).reshape(-1, kf))
    ET.SubElement(domain, "Information", Name="units", Value=mesh.units)
    ET.indent(root)
    ET.ElementTree(root).write(filename, xml_declaration=True, encoding="utf-8")


# ----------------------------------------------------------------------------------------------
# read
# ----------------------------------------------------------------------------------------------
def read_mesh(path) -> Mesh:
    """Read a mesh written by ``write_mesh`` or a gmsh/VTU/VTK/XDMF file from elsewhere.

    Returns a Mesh whose cells are the file's highest-dimensional simplex cells (tri3, tri6, tet4
    or tet10); regions and facet sets come from jaxmorph tags, gmsh physical groups, FEniCSx
    meshtags or other integer cell tags (module docstring). Every problem with the file is a
    MeshError whose message starts with ``mesh file <path>:``.
    """
    path = Path(path)
    fmt = _fmt(path)
    if not path.exists():
        raise MeshError(f"mesh file {path}: does not exist")
    if not path.is_file():
        raise MeshError(f"mesh file {path}: is not a file")
    if path.stat().st_size == 0:
        raise MeshError(f"mesh file {path}: not a valid {_KIND[fmt]} file (empty)")
    try:
        parts = _read_xdmf(path) if fmt == "xdmf" else _read_meshio(path, fmt)
        return _assemble(path, *parts)
    except MeshError as err:
        if f"{path}" in str(err):
            raise
        raise MeshError(f"mesh file {path}: {err}") from err
    except (Exception, SystemExit) as err:  # meshio ends the interpreter on some files: never here
        why = str(err) if str(err) and not isinstance(err, SystemExit) else "meshio's reader gave no reason"
        raise MeshError(f"mesh file {path}: not a valid {_KIND[fmt]} file ({type(err).__name__}: {why})") from err


def _parse_xml(path: Path, fmt: str):
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as err:
        if fmt == "vtu" and b'encoding="raw"' in path.read_bytes():
            return None  # raw appended VTU data is not XML; meshio parses those files itself
        raise MeshError(f"mesh file {path}: not a valid {_KIND[fmt]} file (truncated or "
                        f"malformed XML: {err})") from None


def _read_meshio(path: Path, fmt: str):
    """-> points, blocks [(type, cells)], cell data {name: [per block]}, field data, sets []."""
    import meshio

    if fmt == "vtu":
        root = _parse_xml(path, fmt)
        if root is not None:
            _check_vtu(path, root)
    # the format's own reader: meshio.read prints and calls sys.exit when it fails
    m = {"vtu": meshio.vtu.read, "vtk": meshio.vtk.read, "gmsh": meshio.gmsh.read}[fmt](str(path))
    blocks = [(FROM_MESHIO.get(b.type, b.type), np.asarray(b.data)) for b in m.cells]
    data = {k: [np.asarray(a) for a in v] for k, v in m.cell_data.items()}
    return np.asarray(m.points, dtype=np.float64), blocks, data, dict(m.field_data), []


def _check_vtu(path: Path, root) -> None:
    """Each inline DataArray against its Piece's NumberOfPoints/NumberOfCells (meshio cuts
    longer cell data silently)."""
    wide = root.get("header_type") == "UInt64"
    packed = root.get("compressor") is not None
    for piece in root.iter("Piece"):
        for sec, attr in (("Points", "NumberOfPoints"), ("PointData", "NumberOfPoints"),
                          ("Cells", "NumberOfCells"), ("CellData", "NumberOfCells")):
            if piece.get(attr) is None:
                continue  # meshio names what is missing
            count = int(piece.get(attr))
            for da in piece.findall(f"{sec}/DataArray"):
                name = da.get("Name", "?")
                if sec == "Cells" and name not in ("offsets", "types"):
                    continue
                want = count * int(da.get("NumberOfComponents") or 1)
                got = _vtu_values(da, wide, packed)
                if got is not None and got != want:
                    raise MeshError(f"mesh file {path}: DataArray {name!r} in <{sec}> holds {got} "
                                    f"values, but the Piece declares {attr}={count} ({want} values)")


def _vtu_values(da, wide: bool, packed: bool):
    """Number of values of an inline DataArray (ascii, or base64 from its header); None if unknown."""
    text = (da.text or "").strip()
    if da.get("format", "ascii") == "ascii":
        return len(text.split())
    bits = int("".join(c for c in da.get("type", "") if c.isdigit()) or 0)
    if da.get("format") != "binary" or not bits:
        return None  # appended data: its sizes live in the AppendedData block
    k = 8 if wide else 4
    n = (3 if packed else 1) * k  # compressed: [blocks, block size, last block size, ...]
    try:
        head = np.frombuffer(base64.b64decode(text[: -(-n // 3) * 4])[:n], np.uint64 if wide else np.uint32)
    except ValueError:
        return None
    if not packed:
        return int(head[0]) // (bits // 8)
    blocks, size, last = (int(h) for h in head[:3])
    return ((blocks - 1) * size + (last or size)) // (bits // 8) if blocks else 0


def _read_xdmf(path: Path):
    """Every uniform grid through meshio, merged: the first grid with the top-dimensional cells is
    the mesh, ``facet:<name>`` grids are jaxmorph facet sets, other grids tag sets (FEniCSx)."""
    from meshio.xdmf.main import XdmfReader

    root = _parse_xml(path, "xdmf")
    domain = root.find("Domain")
    if root.tag != "Xdmf" or domain is None:
        raise MeshError(f"mesh file {path}: not an XDMF file (no <Xdmf><Domain>)")
    grids = [g for g in domain.iter("Grid") if g.get("GridType", "Uniform") == "Uniform"]
    if not grids:
        raise MeshError(f"mesh file {path}: no uniform <Grid> in the XDMF file")
    reader = XdmfReader(str(path))
    read = reader.read_xdmf2 if root.get("Version", "3").startswith("2") else reader.read_xdmf3
    parts, first_geo = [], None
    for k, g in enumerate(grids):
        gname = g.get("Name") or f"#{k}"
        tree, geo = _grid_tree(path, root, g, gname, first_geo)
        first_geo = geo if first_geo is None else first_geo
        try:
            m = read(tree)
        except (Exception, SystemExit) as err:
            mixed = tree.find(".//Topology[@TopologyType='Mixed']") is not None
            raise MeshError(f"mesh file {path}: grid {gname!r} is not readable XDMF ({type(err).__name__}: "
                            f"{err}){'; meshio reads Mixed topologies of linear cells only' if mixed else ''}") from err
        pts = np.asarray(m.points, np.float64).reshape(len(m.points), -1) if geo is not None else None
        parts.append((gname, pts, [(FROM_MESHIO.get(b.type, b.type), np.asarray(b.data)) for b in m.cells],
                      {a: [np.asarray(x).reshape(len(x), -1) for x in v] for a, v in m.cell_data.items()}))
    points = parts[0][1]
    for gname, pts, _, _ in parts[1:]:
        if pts is not None and (pts.shape != points.shape or not np.array_equal(pts, points)):
            raise MeshError(f"mesh file {path}: grid {gname!r} has another geometry than grid "
                            f"{parts[0][0]!r}; jaxmorph reads grids that share one geometry")
    types = {t for p in parts for t, _ in p[2]}
    main = next((t for t in _MAIN_ORDER if t in types), None)
    if main is None:
        raise MeshError(f"mesh file {path}: holds no triangle or tetrahedron cells (found {sorted(types)})")
    ftype = CELL_TYPES[main][2]
    im = next(i for i, p in enumerate(parts) if any(t == main for t, _ in p[2]))
    blocks, data = list(parts[im][2]), {a: [x[:, 0] if x.shape[1] == 1 else x for x in v]
                                        for a, v in parts[im][3].items()}
    fsets, sets = [], []
    for i, (gname, _, gblocks, gdata) in enumerate(parts):
        if i == im:
            continue
        for b, (t, rows) in enumerate(gblocks):
            kind = "cells" if t == main else "facets" if t == ftype else None
            tags = {a: tg for a, v in gdata.items() if (tg := _integers(v[b])) is not None}
            if kind == "facets" and gname.startswith("facet:"):
                fsets.append((gname[len("facet:"):], rows))
            elif kind is None:
                warnings.warn(MeshWarning(f"mesh file {path}: grid {gname!r} holds {len(rows)} {t} "
                                          f"cells; jaxmorph keeps {main} cells and {ftype} facets "
                                          f"only, so its tags are dropped"), stacklevel=3)
            elif tags:  # meshtags: every listed entity is tagged, whatever the value
                sets += [(kind, f"{a}{int(v)}", rows[tg == v]) for a, tg in tags.items() for v in np.unique(tg)]
            else:
                sets.append((kind, gname, rows))
    nb = len(blocks)
    blocks += [(ftype, rows) for _, rows in fsets]
    data = {a: v + [np.zeros(len(r), np.int64) for _, r in fsets] for a, v in data.items()}
    for j, (name, _) in enumerate(fsets):
        data[f"facet:{name}"] = [np.full(len(c), int(i == nb + j), np.int64) for i, (_, c) in enumerate(blocks)]
    info = domain.find("Information[@Name='units']")
    field = {f"units:{info.get('Value')}": np.array([0, 0])} if info is not None else {}
    return points, blocks, data, field, sets


def _grid_tree(path: Path, root, grid, gname: str, shared):
    """A one-grid XDMF tree for meshio, with ``xi:include`` and DataItem references resolved and
    Information left out, and the resolved geometry DataItem. A geometry that is ``shared`` (the
    first grid's, read already) becomes a one-point stand-in; then the second result is None."""
    out = ET.Element(grid.tag, grid.attrib)
    geo = None
    for child in grid:
        if child.tag.rsplit("}", 1)[-1] == "include":
            child = _find(path, root, child.get("xpointer", ""), f"xi:include in grid {gname!r}")
        if child.tag not in ("Geometry", "Topology", "Attribute"):
            continue
        where = f"Attribute {child.get('Name')!r}" if child.tag == "Attribute" else child.tag
        where += f" in grid {gname!r}"
        items = [_find(path, root, (it.text or "").strip() if it.get("Reference") == "XML"
                       else it.get("Reference"), where) if "Reference" in it.attrib else it
                 for it in child.findall("DataItem")]
        node = ET.SubElement(out, child.tag, child.attrib)
        if child.tag == "Geometry" and items and items[0] is shared:
            stand_in = ET.SubElement(node, "DataItem", Dimensions="1 3", Format="XML")
            stand_in.text = "0 0 0"
            node.attrib = {"GeometryType": "XYZ"}
            continue
        for it in items:
            _check_item(path, it, where)
            node.append(it)
        if child.tag == "Geometry":
            geo = items[0] if items else None
    top = ET.Element("Xdmf", Version=root.get("Version", "3.0"))
    ET.SubElement(top, "Domain").append(out)
    return top, geo


def _find(path: Path, root, xpath: str, where: str):
    """The element an XDMF reference or xi:include xpointer (an absolute XPath) points at."""
    x = xpath.strip()
    x = x[len("xpointer("):-1] if x.startswith("xpointer(") and x.endswith(")") else x
    el = root.find("./" + x[len("/Xdmf/"):]) if x.startswith("/Xdmf/") else None
    if el is None:
        raise MeshError(f"mesh file {path}: {where} refers to {xpath!r}, which is not in the file")
    return el


def _check_item(path: Path, item, where: str) -> None:
    """The declared Dimensions of a DataItem against its data (XML text or HDF5 dataset)."""
    dims = item.get("Dimensions")
    if dims is None:
        raise MeshError(f"mesh file {path}: DataItem of {where} has no Dimensions")
    try:
        want = int(np.prod([int(d) for d in dims.split()]))
    except ValueError:
        raise MeshError(f"mesh file {path}: DataItem of {where} has Dimensions {dims!r}, not integers") from None
    item.text = item.text or ""  # an empty item is <DataItem/>, without text, which meshio needs
    fmt, text = item.get("Format", "XML"), item.text.strip()
    got = None
    if fmt == "XML":
        got = len(text.split())
    elif fmt == "HDF":
        import h5py

        fname, _, key = text.partition(":")
        h5 = path.parent / fname
        if not h5.is_file():
            raise MeshError(f"mesh file {path}: DataItem of {where} refers to {h5}, which does not exist")
        try:
            with h5py.File(h5, "r") as f:
                ds = f.get(key.lstrip("/"))
                got = int(ds.size) if isinstance(ds, h5py.Dataset) else -1
        except OSError as err:
            raise MeshError(f"mesh file {path}: {h5} (data of {where}) is not a readable HDF5 file "
                            f"({err})") from err
        if got < 0:
            raise MeshError(f"mesh file {path}: DataItem of {where} refers to {key!r}, not a dataset of {h5}")
    if got is not None and got != want:
        raise MeshError(f"mesh file {path}: DataItem of {where} declares Dimensions \"{dims}\" "
                        f"({want} values) but holds {got}")
    if fmt == "XML" and item.get("Format") is None:
        item.set("Format", "XML")  # meshio needs the attribute; XML is the XDMF default


def _integers(a):
    """One integer per row of ``a`` (ints, or floats of integer value), else None."""
    a = np.asarray(a).reshape(len(a), -1)
    if a.shape[1] != 1 or a.dtype.kind not in "iuf":
        return None
    a = a[:, 0]
    if a.dtype.kind == "f" and not np.all(np.isfinite(a) & (a == np.round(a))):
        return None
    return a.astype(np.int64)


def _assemble(path, points, blocks, cell_data, field, sets) -> Mesh:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise MeshError(f"mesh file {path}: points of shape {points.shape}, expected (N, 2) or (N, 3)")
    N = points.shape[0]
    types = {t for t, _ in blocks}
    main = next((t for t in _MAIN_ORDER if t in types), None)
    if main is None:
        raise MeshError(f"mesh file {path}: holds no triangle or tetrahedron cells (found {sorted(types)})")
    dim = CELL_TYPES[main][0]
    if any(t in types for t in _MAIN_ORDER if t != main and CELL_TYPES[t][0] == dim):
        raise MeshError(f"mesh file {path}: mixes linear and quadratic {dim}D cells ({sorted(types)})")
    ftype = CELL_TYPES[main][2]
    for what, t, c in [(f"{MESHIO_NAMES[t]} block {i}", t, c) for i, (t, c) in enumerate(blocks)
                       if t in (main, ftype)] + [(f"set {n!r}", main if k == "cells" else ftype, c)
                                                 for k, n, c in sets]:
        if c.ndim != 2 or c.shape[1] != _NODES[t] or (c.size and c.dtype.kind not in "iu"):
            raise MeshError(f"mesh file {path}: {what}: node indices of shape {c.shape} and dtype "
                            f"{c.dtype}, expected integers of shape (n, {_NODES[t]})")
        bad = np.nonzero(np.any((c < 0) | (c >= N), axis=1))[0]
        if bad.size:
            raise MeshError(f"mesh file {path}: {what}: row {int(bad[0])} has node indices "
                            f"{c[bad[0]].tolist()} outside [0, {N}) ({bad.size} such rows)")
    for name, arrays in cell_data.items():
        if [len(a) for a in arrays] != [len(c) for _, c in blocks]:
            raise MeshError(f"mesh file {path}: cell data {name!r} has {[len(a) for a in arrays]} "
                            f"values per cell block, the blocks {[len(c) for _, c in blocks]} cells")
    mi = [i for i, (t, _) in enumerate(blocks) if t == main]
    fi = [i for i, (t, _) in enumerate(blocks) if t == ftype]
    cells = np.concatenate([blocks[i][1] for i in mi]).astype(np.int64)
    kf = _NODES[ftype]
    fac_all = np.concatenate([blocks[i][1] for i in fi]).astype(np.int64) if fi else np.zeros((0, kf), np.int64)

    def gather(name, idx):
        if name not in cell_data:
            return None
        return np.concatenate([np.asarray(cell_data[name][i]).reshape(-1) for i in idx]) if idx \
            else np.zeros(0, dtype=np.int64)

    regions, facets = {}, {}
    units = next((k[len("units:"):] for k in list(cell_data) + list(field) if k.startswith("units:")), "mm")
    if "facet_set" in cell_data or any(k.startswith(("region:", "facet:")) for k in cell_data):
        rnames = [k for k in cell_data if k.startswith("region:")]
        order = {k: int(np.asarray(field[k]).ravel()[0]) for k in rnames if k in field}
        pos = {k: len(rnames) + i for i, k in enumerate(rnames)}
        rnames.sort(key=lambda k: order.get(k, pos[k]))
        for k in rnames:
            regions[k[len("region:"):]] = np.nonzero(gather(k, mi))[0].astype(np.int64)
        fnames = [k for k in cell_data if k.startswith("facet:")]
        if fnames:  # per-set membership arrays (jaxmorph files)
            for k in fnames:
                facets[k[len("facet:"):]] = fac_all[gather(k, fi) == 1]
        else:  # tags, named through field data when the format kept it
            ftags = gather("facet_set", fi)
            fsets = sorted((int(np.asarray(v).ravel()[0]), k[len("facet:"):]) for k, v in field.items()
                           if k.startswith("facet:"))
            known = {t for t, _ in fsets}
            if ftags is not None:
                fsets += [(int(t), f"facet{int(t)}") for t in np.unique(ftags) if t > 0 and t not in known]
            for t, name in sorted(fsets):
                facets[name] = fac_all[ftags == t] if ftags is not None else np.zeros((0, kf), np.int64)
    else:
        _map_tags(path, blocks, cell_data, field, main, mi, fi, fac_all, regions, facets)
    for kind, name, rows in sets:  # FEniCSx meshtags and unnamed grids of XDMF files
        if kind == "facets":
            facets.setdefault(name, rows.astype(np.int64))
            continue
        nv = dim + 1
        key = {tuple(r): e for e, r in enumerate(np.sort(cells[:, :nv], axis=1).tolist())}
        idx = np.array([key.get(tuple(r), -1) for r in np.sort(rows[:, :nv], axis=1).tolist()], np.int64)
        if np.any(idx < 0):
            raise MeshError(f"mesh file {path}: {int(np.sum(idx < 0))} cells of tag set {name!r} are "
                            f"not cells of the mesh (first: nodes {rows[np.argmax(idx < 0)].tolist()})")
        regions.setdefault(name, np.sort(idx))

    # drop points no cell uses (gmsh geometry points) and renumber
    used = np.zeros(N, dtype=bool)
    used[cells.ravel()] = True
    bad = np.nonzero(used & ~np.all(np.isfinite(points), axis=1))[0]
    if bad.size:
        raise MeshError(f"mesh file {path}: point {int(bad[0])} has a non-finite coordinate "
                        f"{points[bad[0]].tolist()} ({bad.size} such points)")
    if not used.all():
        new = -np.ones(N, dtype=np.int64)
        new[used] = np.arange(int(used.sum()))
        points, cells = points[used], new[cells]
        for name in facets:
            f = new[facets[name]]
            if np.any(f < 0):
                raise MeshError(f"mesh file {path}: facet set {name!r} uses points that no cell uses")
            facets[name] = f
    if dim == 2 and points.shape[1] == 3:
        if np.any(points[:, 2] != 0.0):
            raise MeshError(f"mesh file {path}: triangle mesh with non-planar points (z ≠ 0); "
                            f"jaxmorph triangles live in the xy plane")
        points = points[:, :2]
    if dim == 3 and points.shape[1] != 3:
        raise MeshError(f"mesh file {path}: tetrahedra need 3D points, the file has {points.shape[1]}D")
    return Mesh(np.ascontiguousarray(points, dtype=np.float64), cells, main, regions, facets, units)


def _map_tags(path, blocks, cell_data, field, main, mi, fi, fac_all, regions, facets) -> None:
    """Regions and facet sets from integer tag arrays of a file from another tool (in place)."""
    dim, ftype = CELL_TYPES[main][0], CELL_TYPES[main][2]
    names = {(int(v[0]), int(v[1])): k for k, v in field.items() if np.size(v) >= 2}
    keys = [k for k in _KNOWN_TAGS if k in cell_data] + \
        [k for k in cell_data if k not in _KNOWN_TAGS + _NOT_TAGS and not k.startswith("units:")]
    for j, key in enumerate(keys):
        known = key in _KNOWN_TAGS  # other arrays count only if integer (float: stress, quality…)
        arrays = [_integers(a) if known or np.asarray(a).dtype.kind in "iu" else None for a in cell_data[key]]
        if any(a is None for a in arrays):
            if known:
                warnings.warn(MeshWarning(f"mesh file {path}: cell data {key!r} has non-integer "
                                          f"values or several per cell; not mapped to regions"), stacklevel=4)
            continue
        tagged = np.unique(np.concatenate(arrays))
        if not known and np.count_nonzero(tagged > 0) > _MAX_TAGS:
            warnings.warn(MeshWarning(f"mesh file {path}: integer cell data {key!r} has "
                                      f"{np.count_nonzero(tagged > 0)} distinct values, more like an "
                                      f"id per cell than set tags; not mapped (name the array "
                                      f"'cell_tags' to map it)"), stacklevel=4)
            continue
        prefix = "physical" if key == "gmsh:physical" else key
        use_names = j == 0  # field data names the first tag array's values (gmsh physical names)
        for idx, out, d, rows in ((mi, regions, dim, None), (fi, facets, dim - 1, fac_all)):
            tags = np.concatenate([arrays[i] for i in idx]) if idx else np.zeros(0, np.int64)
            for t in np.unique(tags):
                name = names.get((int(t), d)) if use_names else None
                if t > 0 or name is not None:
                    sel = np.nonzero(tags == t)[0] if rows is None else rows[tags == t]
                    out.setdefault(name or f"{prefix}{int(t)}", sel)
        lost = {blocks[i][0]: sorted({int(t) for t in np.unique(a) if t > 0})
                for i, a in enumerate(arrays) if i not in mi + fi}
        lost = {t: v for t, v in lost.items() if v}
        if lost:
            warnings.warn(MeshWarning(f"mesh file {path}: cell data {key!r} tags cells that are neither "
                                      f"{main} cells nor {ftype} facets ({lost}, type: tag values); "
                                      f"those tags are dropped"), stacklevel=4)
