"""Reading mesh files: checks of the declared sizes against the data (VTU, XDMF DataItems and
their HDF5 datasets), meshio's readers kept from ending the interpreter, XDMF grids split and
merged; the regions and facet sets are made in :mod:`jaxmorph.mesh.io.tags`."""

from __future__ import annotations

import base64
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from jaxmorph.errors import MeshError, MeshWarning
from jaxmorph.io.confined import input_file, referenced_file, require_bytes
from jaxmorph.mesh.io.formats import KIND, MAIN_ORDER, file_format
from jaxmorph.mesh.io.tags import assemble, integers
from jaxmorph.mesh.mesh import CELL_TYPES, Mesh
from jaxmorph.mesh.topology import FROM_MESHIO

__all__ = ["read_mesh"]


def read_mesh(path) -> Mesh:
    """Read a mesh written by ``write_mesh`` or a gmsh/VTU/VTK/XDMF file from elsewhere.

    Returns a Mesh whose cells are the file's highest-dimensional simplex cells (tri3, tri6, tet4
    or tet10); regions and facet sets come from jaxmorph tags, gmsh physical groups, FEniCSx
    meshtags or other integer cell tags (:mod:`jaxmorph.mesh.io`). Every problem with the file is a
    MeshError whose message starts with ``mesh file <path>:``.
    """
    path = Path(path)
    fmt = file_format(path)
    input_file(path, "mesh file", MeshError)  # a folder, pipe or device is refused before opening
    if path.stat().st_size == 0:
        raise MeshError(f"mesh file {path}: not a valid {KIND[fmt]} file (empty)")
    try:
        parts = _read_xdmf(path) if fmt == "xdmf" else _read_meshio(path, fmt)
        return assemble(path, *parts)
    except MeshError as err:
        if f"{path}" in str(err):
            raise
        raise MeshError(f"mesh file {path}: {err}") from err
    except (Exception, SystemExit) as err:  # meshio ends the interpreter on some files: never here
        why = str(err) if str(err) and not isinstance(err, SystemExit) else "meshio's reader gave no reason"
        raise MeshError(f"mesh file {path}: not a valid {KIND[fmt]} file ({type(err).__name__}: {why})") from err


def _parse_xml(path: Path, fmt: str):
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as err:
        if fmt == "vtu" and b'encoding="raw"' in path.read_bytes():
            return None  # raw appended VTU data is not XML; meshio parses those files itself
        raise MeshError(f"mesh file {path}: not a valid {KIND[fmt]} file (truncated or "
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
    main = next((t for t in MAIN_ORDER if t in types), None)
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
            tags = {a: tg for a, v in gdata.items() if (tg := integers(v[b])) is not None}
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
    elif fmt == "Binary":
        # raw numbers in another file: confined to this file's folder, and as many bytes as the
        # declared shape needs — checked before meshio allocates or reads anything
        raw = referenced_file(path, text, f"DataItem of {where}", MeshError, prefix=f"mesh file {path}")
        precision = item.get("Precision", "4")
        if precision not in ("1", "2", "4", "8"):
            raise MeshError(f"mesh file {path}: DataItem of {where} has Precision {precision!r}; use 1, 2, 4 or 8")
        try:
            seek = int(item.get("Seek", "0"))
        except ValueError:
            raise MeshError(f"mesh file {path}: DataItem of {where} has Seek {item.get('Seek')!r}, not an integer") from None
        require_bytes(raw, want * int(precision), f"mesh file {path}: DataItem of {where}", MeshError,
                      offset=seek)
        item.text = str(raw)
    elif fmt == "HDF":
        import h5py

        fname, _, key = text.partition(":")
        h5 = referenced_file(path, fname, f"DataItem of {where}", MeshError, prefix=f"mesh file {path}")
        try:
            with h5py.File(h5, "r") as f:
                ds = f.get(key.lstrip("/"))
                got = int(ds.size) if isinstance(ds, h5py.Dataset) else -1
        except OSError as err:
            raise MeshError(f"mesh file {path}: {h5} (data of {where}) is not a readable HDF5 file "
                            f"({err})") from err
        if got < 0:
            raise MeshError(f"mesh file {path}: DataItem of {where} refers to {key!r}, not a dataset of {h5}")
    elif fmt != "XML":
        raise MeshError(f"mesh file {path}: DataItem of {where} has Format {fmt!r}; jaxmorph reads XML, HDF and "
                        f"Binary")
    if got is not None and got != want:
        raise MeshError(f"mesh file {path}: DataItem of {where} declares Dimensions \"{dims}\" "
                        f"({want} values) but holds {got}")
    if fmt == "XML" and item.get("Format") is None:
        item.set("Format", "XML")  # meshio needs the attribute; XML is the XDMF default
