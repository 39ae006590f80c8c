"""Mesh files: VTU/VTK (through meshio), XDMF (inline XML, self-contained) and gmsh .msh reading.

What a jaxmorph file holds, whatever the format:

* one cell block of the mesh's cell type (meshio names: triangle, triangle6, tetra, tetra10);
* one cell block per facet set, of the facet type (line, line3, triangle, triangle6);
* cell data ``region:<name>`` (0/1 per cell; regions may overlap), ``region_id`` (the index of
  a cell's last region, -1 if none, for viewing) and ``facet_set`` (0 on mesh cells, the set's
  tag 1, 2, … on facet cells);
* field data ``facet:<name>`` = [tag, facet dim], ``region:<name>`` = [index, dim] (order), and
  ``units:<unit>``.

A write/read round trip reproduces points, cells, regions (as sorted index arrays), facet sets
(rows in order) and units exactly. Writing is atomic: a temporary file in the target directory
is moved over the target with ``os.replace``.

meshio's XDMF support needs h5py (for reading too), which is not a jaxmorph dependency, so
``.xdmf`` is written and read here: a spatial collection with a ``cells`` grid and one
``facet:<name>`` grid per set, sharing one inline geometry DataItem, floats printed with 17
significant digits (exact). Plain single-grid XDMF files from other tools are read as well.

Meshes from elsewhere (gmsh ``.msh`` with physical groups, via meshio): cells of the top
dimension become regions named after their physical group (``physical<tag>`` when unnamed),
facets of one dimension lower become facet sets likewise. Points that no cell uses (gmsh keeps
geometry points) are dropped and the indices renumbered.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from io import StringIO
from pathlib import Path

import numpy as np

from jaxmorph.errors import MeshError
from jaxmorph.mesh.mesh import CELL_TYPES, Mesh
from jaxmorph.mesh.topology import FROM_MESHIO, MESHIO_NAMES

__all__ = ["read_mesh", "write_mesh"]

_FACET_DIM = {"line2": 1, "line3": 1, "tri3": 2, "tri6": 2}
_NODES = {"line2": 2, "line3": 3, "tri3": 3, "tri6": 6, "tet4": 4, "tet10": 10}
_XDMF_TYPE = {"tri3": "Triangle", "tri6": "Triangle_6", "tet4": "Tetrahedron",
              "tet10": "Tetrahedron_10", "line2": "Polyline", "line3": "Edge_3"}
_FROM_XDMF = {v.lower(): k for k, v in _XDMF_TYPE.items()}
_FROM_XDMF.update({"tri_6": "tri6", "tet_10": "tet10", "edge_2": "line2"})
#: preference when a file holds several cell dimensions: the mesh is the highest one
_MAIN_ORDER = ["tet10", "tet4", "tri6", "tri3"]


# ----------------------------------------------------------------------------------------------
# write
# ----------------------------------------------------------------------------------------------
def _fmt(path: Path) -> str:
    ext = path.suffix.lower()
    if ext in (".xdmf", ".xmf"):
        return "xdmf"
    if ext == ".vtu":
        return "vtu"
    if ext == ".vtk":
        return "vtk"
    if ext == ".msh":
        return "gmsh"
    raise MeshError(f"unsupported mesh file extension {ext!r} for {path}; use .vtu, .vtk, .xdmf "
                    f"(write/read) or .msh (read)")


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


def write_mesh(path, mesh: Mesh) -> Path:
    """Write ``mesh`` to ``path`` (.vtu, .vtk or .xdmf) atomically; returns the path.

    Regions, facet sets and units are stored as described in the module docstring.
    """
    path = Path(path)
    fmt = _fmt(path)
    if fmt == "gmsh":
        raise MeshError("writing .msh is not supported (overlapping regions have no gmsh form); "
                        "write .vtu or .xdmf")
    from jaxmorph.io.atomic import atomic_path  # at call time: jaxmorph.io imports the mesh package

    blocks, data, field = _layout(mesh)
    with atomic_path(path, f".tmp{path.suffix}") as tmp:
        if fmt == "xdmf":
            _write_xdmf(tmp, mesh, blocks, data, field)
        else:
            import meshio

            m = meshio.Mesh(_points3(mesh.points), [(MESHIO_NAMES[t], c) for t, c in blocks],
                            cell_data=data, field_data=field)
            meshio.write(tmp, m, file_format=fmt)
    return path


def _text(a: np.ndarray, fmt: str) -> str:
    """Whitespace-separated text of a (rows, cols) array, one row a line."""
    s = StringIO()
    np.savetxt(s, a, fmt=fmt)
    return "\n" + s.getvalue()


def _data_item(parent, a: np.ndarray, **attrib):
    a = np.asarray(a)
    is_float = np.issubdtype(a.dtype, np.floating)
    item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(str(d) for d in a.shape),
                         NumberType="Float" if is_float else "Int", Precision="8", Format="XML",
                         **attrib)
    item.text = _text(a.reshape(a.shape[0], -1), "%.17g" if is_float else "%d") if a.size else ""
    return item


def _write_xdmf(filename, mesh: Mesh, blocks, data, field):
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    _data_item(domain, _points3(mesh.points), Name="points")
    coll = ET.SubElement(domain, "Grid", Name="mesh", GridType="Collection", CollectionType="Spatial")

    def grid(name, ctype, cells):
        g = ET.SubElement(coll, "Grid", Name=name, GridType="Uniform")
        topo = ET.SubElement(g, "Topology", TopologyType=_XDMF_TYPE[ctype],
                             NumberOfElements=str(cells.shape[0]), NodesPerElement=str(cells.shape[1]))
        _data_item(topo, cells)
        geo = ET.SubElement(g, "Geometry", GeometryType="XYZ")
        ref = ET.SubElement(geo, "DataItem", Reference="XML")
        ref.text = '/Xdmf/Domain/DataItem[@Name="points"]'
        return g

    g = grid("cells", mesh.cell_type, blocks[0][1])
    for name, arrays in data.items():
        if name == "facet_set" or name.startswith(("facet:", "units:")):
            continue
        att = ET.SubElement(g, "Attribute", Name=name, AttributeType="Scalar", Center="Cell")
        _data_item(att, arrays[0])
    ftype = mesh.facet_type
    kf = _NODES[ftype]
    for name, fac in mesh.facets.items():
        grid(f"facet:{name}", ftype, np.asarray(fac, dtype=np.int64).reshape(-1, kf))
    for key in field:
        if key.startswith("units:"):
            ET.SubElement(domain, "Information", Name="units", Value=key[len("units:"):])
    ET.ElementTree(root).write(filename, xml_declaration=True, encoding="utf-8")


# ----------------------------------------------------------------------------------------------
# read
# ----------------------------------------------------------------------------------------------
def _read_item(item, root, base: Path) -> np.ndarray:
    if "Reference" in item.attrib:
        xpath = (item.text or "").strip() if item.attrib["Reference"] == "XML" else item.attrib["Reference"]
        name = None
        if "@Name=" in xpath:
            name = xpath.split("@Name=")[1].strip("\"']")
        for cand in root.iter("DataItem"):
            if name is not None and cand.get("Name") == name and "Reference" not in cand.attrib:
                return _read_item(cand, root, base)
        raise MeshError(f"XDMF reference {xpath!r} not found")
    dims = [int(d) for d in item.get("Dimensions").split()]
    fmt = item.get("Format", "XML")
    ntype = item.get("NumberType", item.get("DataType", "Float"))
    dtype = np.float64 if ntype.lower() == "float" else np.int64
    if fmt == "XML":
        text = (item.text or "").strip()
        a = np.fromstring(text, dtype=dtype, sep=" ") if text else np.zeros(0, dtype=dtype)
        return a.reshape(dims)
    if fmt == "HDF":
        try:
            import h5py
        except ImportError:
            raise MeshError("this XDMF file keeps its data in HDF5, which needs h5py "
                            "(not installed); re-export it with inline XML data or as .vtu") from None
        fname, h5path = item.text.strip().split(":")
        with h5py.File(base / fname, "r") as f:
            return np.asarray(f[h5path.lstrip("/")][()]).reshape(dims)
    raise MeshError(f"unsupported XDMF data format {fmt!r}")


def _read_xdmf(path: Path):
    """-> points, blocks [(jaxmorph type, cells)], cell_data {name: [per block]}, field_data."""
    root = ET.parse(path).getroot()
    base = path.parent
    domain = root.find("Domain")
    if domain is None:
        raise MeshError(f"{path} is not an XDMF file (no Domain)")
    uniform = [g for g in domain.iter("Grid") if g.get("GridType", "Uniform") == "Uniform"]
    if not uniform:
        raise MeshError(f"{path} holds no uniform grid")
    points, blocks, raw, field = None, [], [], {}
    for g in uniform:
        topo = g.find("Topology")
        ttype = (topo.get("TopologyType") or topo.get("Type") or "").lower()
        if ttype not in _FROM_XDMF:
            raise MeshError(f"unsupported XDMF topology {ttype!r} in grid {g.get('Name')!r}")
        ctype = _FROM_XDMF[ttype]
        geo = g.find("Geometry")
        gtype = geo.get("GeometryType", geo.get("Type", "XYZ"))
        pts = _read_item(geo.find("DataItem"), root, base)
        if gtype == "XY":
            pts = np.column_stack([pts, np.zeros(pts.shape[0])])
        elif gtype != "XYZ":
            raise MeshError(f"unsupported XDMF geometry {gtype!r}")
        if points is None:
            points = pts
        elif pts.shape != points.shape or not np.array_equal(pts, points):
            raise MeshError(f"{path}: grids with different geometries are not supported")
        cells = _read_item(topo.find("DataItem"), root, base).reshape(-1, _NODES[ctype]).astype(np.int64)
        atts = {a.get("Name"): _read_item(a.find("DataItem"), root, base).reshape(-1)
                for a in g.findall("Attribute") if a.get("Center") == "Cell"}
        blocks.append((ctype, cells))
        raw.append((g.get("Name", ""), atts))
    names = [n for n, _ in raw]
    if any(n.startswith("facet:") for n in names):  # a jaxmorph collection
        cell_data = {}
        tags = []
        t = 0
        for (gname, atts), (ctype, cells) in zip(raw, blocks):
            if gname.startswith("facet:"):
                t += 1
                field[gname] = np.array([t, _FACET_DIM.get(ctype, 0)])
                tags.append(np.full(cells.shape[0], t, dtype=np.int64))
            else:
                tags.append(np.zeros(cells.shape[0], dtype=np.int64))
        cell_data["facet_set"] = tags
        keys = [k for _, atts in raw for k in atts]
        for k in dict.fromkeys(keys):
            cell_data[k] = [atts.get(k, np.zeros(c.shape[0], dtype=np.int64))
                            for (_, atts), (_, c) in zip(raw, blocks)]
        for i, k in enumerate(x for x in dict.fromkeys(keys) if x.startswith("region:")):
            field[k] = np.array([i, 0])
    else:
        keys = dict.fromkeys(k for _, atts in raw for k in atts)
        cell_data = {k: [atts.get(k, np.zeros(c.shape[0], dtype=np.int64))
                         for (_, atts), (_, c) in zip(raw, blocks)] for k in keys}
    info = domain.find("Information[@Name='units']")
    if info is not None:
        field[f"units:{info.get('Value')}"] = np.array([0, 0])
    return points, blocks, cell_data, field


def _read_meshio(path: Path):
    import meshio

    try:
        m = meshio.read(path)
    except Exception as err:  # meshio raises assorted errors for bad files
        raise MeshError(f"cannot read mesh file {path}: {err}") from err
    blocks, keep = [], []
    for i, b in enumerate(m.cells):
        if b.type in FROM_MESHIO:
            blocks.append((FROM_MESHIO[b.type], np.asarray(b.data, dtype=np.int64)))
            keep.append(i)
    cell_data = {k: [np.asarray(v[i]).reshape(len(m.cells[i].data), -1)[:, 0] for i in keep]
                 for k, v in m.cell_data.items()}
    return np.asarray(m.points, dtype=np.float64), blocks, cell_data, dict(m.field_data)


def read_mesh(path) -> Mesh:
    """Read a mesh written by ``write_mesh`` (or a gmsh/VTU/XDMF file from elsewhere).

    Returns a Mesh whose cells are the file's highest-dimensional simplex cells (tri3, tri6, tet4
    or tet10); regions and facet sets come from jaxmorph tags or gmsh physical groups.
    """
    path = Path(path)
    if not path.exists():
        raise MeshError(f"mesh file {path} does not exist")
    fmt = _fmt(path)
    points, blocks, cell_data, field = _read_xdmf(path) if fmt == "xdmf" else _read_meshio(path)
    return _assemble(path, points, blocks, cell_data, field)


def _assemble(path, points, blocks, cell_data, field) -> Mesh:
    types = {t for t, _ in blocks}
    main = next((t for t in _MAIN_ORDER if t in types), None)
    if main is None:
        raise MeshError(f"{path} holds no triangle or tetrahedron cells (found {sorted(types)})")
    dim = CELL_TYPES[main][0]
    if any(t in types for t in _MAIN_ORDER if t != main and CELL_TYPES[t][0] == dim):
        raise MeshError(f"{path} mixes linear and quadratic {dim}D cells ({sorted(types)})")
    ftype = CELL_TYPES[main][2]
    mi = [i for i, (t, _) in enumerate(blocks) if t == main]
    fi = [i for i, (t, _) in enumerate(blocks) if t == ftype]
    cells = np.concatenate([blocks[i][1] for i in mi])
    kf = _NODES[ftype]
    fac_all = np.concatenate([blocks[i][1] for i in fi]) if fi else np.zeros((0, kf), np.int64)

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
            sets = sorted((int(np.asarray(v).ravel()[0]), k[len("facet:"):]) for k, v in field.items()
                          if k.startswith("facet:"))
            known = {t for t, _ in sets}
            if ftags is not None:
                sets += [(int(t), f"facet{int(t)}") for t in np.unique(ftags) if t > 0 and t not in known]
            for t, name in sorted(sets):
                facets[name] = fac_all[ftags == t] if ftags is not None else np.zeros((0, kf), np.int64)
    elif "gmsh:physical" in cell_data:
        names = {(int(v[0]), int(v[1])): k for k, v in field.items() if np.size(v) >= 2}
        ptag = gather("gmsh:physical", mi)
        for t in np.unique(ptag):
            if t > 0 or (int(t), dim) in names:
                regions[names.get((int(t), dim), f"physical{int(t)}")] = np.nonzero(ptag == t)[0]
        ftag = gather("gmsh:physical", fi)
        if ftag is not None:
            for t in np.unique(ftag):
                facets[names.get((int(t), dim - 1), f"physical{int(t)}")] = fac_all[ftag == t]

    # drop points no cell uses (gmsh geometry points) and renumber
    used = np.zeros(points.shape[0], dtype=bool)
    used[cells.ravel()] = True
    if not used.all():
        new = -np.ones(points.shape[0], dtype=np.int64)
        new[used] = np.arange(int(used.sum()))
        points, cells = points[used], new[cells]
        for name in facets:
            f = new[facets[name]]
            if np.any(f < 0):
                raise MeshError(f"{path}: facet set {name!r} uses points that no cell uses")
            facets[name] = f
    if dim == 2:
        if points.shape[1] == 3:
            if np.any(points[:, 2] != 0.0):
                raise MeshError(f"{path}: triangle mesh with non-planar points (z ≠ 0); "
                                f"jaxmorph triangles live in the xy plane")
            points = points[:, :2]
    return Mesh(np.ascontiguousarray(points, dtype=np.float64), cells, main, regions, facets, units)
