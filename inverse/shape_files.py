"""Shape target files: point clouds, surface and volume meshes (jaxmorph's VTU outputs give their
deformed outer surface), and segmented 3D masks (marching cubes, the ``[imaging]`` extra), read
into a validated :class:`~jaxmorph.inverse.shape.ShapeData` (:func:`read_shape`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.target_text import _EXPECTED, _is_number, _read_text
from jaxmorph.io.confined import input_file

__all__ = ["read_shape"]


_POINT_SUFFIXES = (".csv", ".txt", ".xyz")
#: meshio cell types that make a file a volume mesh: tetrahedra, or triangles in a plane
_VOLUME_3D = ("tetra10", "tetra")
_VOLUME_2D = ("triangle6", "triangle")


def _table_points(p: Path):
    """Rows of numbers from a .csv (commas) / .txt / .xyz (whitespace or commas); one non-numeric
    first row (a header such as ``x,y,z``) is skipped."""
    text = _read_text(p, "point cloud")
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        f = [s.strip() for s in line.split(",")] if p.suffix.lower() == ".csv" else line.replace(",", " ").split()
        rows.append((lineno, f))
    header = None
    if rows and not all(_is_number(s) for s in rows[0][1]):
        header = rows.pop(0)
    if not rows:
        raise ParameterError(f"point cloud file {p}: no coordinate rows"
                             + (f" under the header {','.join(header[1])!r}" if header else ""))
    ncol = len(rows[0][1])
    out = np.empty((len(rows), ncol))
    for i, (lineno, f) in enumerate(rows):
        if len(f) != ncol:
            raise ParameterError(f"point cloud file {p}: line {lineno} has {len(f)} columns, the first "
                                 f"coordinate row {ncol}")
        for j, s in enumerate(f):
            try:
                out[i, j] = float(s)
            except ValueError:
                col = header[1][j] if header and j < len(header[1]) else f"column {j + 1}"
                raise ParameterError(f"point cloud file {p}: line {lineno}, {col!r}: {s!r} is not a number") from None
    return out, f"{len(out)} points from {p.name}"


def _flat_simplices(points, cells, cell_type: str):
    """Flat simplices (T, d, d) of surface cells (``tri3``/``tri6`` in 3D, ``line2``/``line3`` in
    2D; quadratic ones cut at their midpoints into 4 triangles / 2 segments)."""
    from jaxmorph.mesh.surface import surface_map

    sm = surface_map(np.asarray(cells, dtype=np.int64), cell_type, 2)
    return np.asarray(sm.simplices(np.asarray(points)))


_SURFACE_3D = {"triangle": "tri3", "triangle6": "tri6"}
_SURFACE_2D = {"line": "line2", "line3": "line3"}


def _mesh_points(p: Path):
    """(points, flat simplices or None, note) of a meshio-readable file: deformed (points +
    ``displacement``) when the file carries a displacement; of a volume mesh only the outer
    boundary surface, as its facets; of a surface mesh its cells."""
    import meshio

    from jaxmorph.errors import MeshError
    from jaxmorph.mesh.topology import FROM_MESHIO, boundary_facets

    input_file(p, "shape target file")
    if p.stat().st_size == 0:
        raise ParameterError(f"shape target file {p}: is empty (0 bytes); {_EXPECTED['target']}")
    try:
        m = meshio.read(p)
    except (Exception, SystemExit) as err:  # meshio calls sys.exit on some malformed files
        raise ParameterError(f"shape target file {p}: cannot be read as a mesh or point cloud "
                             f"({type(err).__name__}: {err}); {_EXPECTED['target']}") from None
    ref = np.asarray(m.points, dtype=np.float64)
    if ref.ndim != 2 or ref.shape[0] == 0 or ref.shape[1] not in (2, 3):
        raise ParameterError(f"shape target file {p}: points of shape {ref.shape}, expected (N, 2) or (N, 3)")
    planar = ref.shape[1] == 2 or bool(np.all(ref[:, 2] == 0))
    key = next((k for k in m.point_data if k.lower() == "displacement"), None)
    pts = ref.copy()
    if key is not None:
        d = np.asarray(m.point_data[key], dtype=np.float64)
        if d.ndim != 2 or d.shape[0] != len(ref) or d.shape[1] not in (2, 3):
            raise ParameterError(f"shape target file {p}: point data {key!r} of shape {d.shape}, "
                                 f"expected ({len(ref)}, 2 or 3)")
        if d.shape[1] > pts.shape[1]:
            pts = np.pad(pts, ((0, 0), (0, d.shape[1] - pts.shape[1])))
        pts[:, : d.shape[1]] += d
    if planar:
        pts = pts[:, :2]
    for b in m.cells:
        c = np.asarray(b.data)
        if c.size and (c.min() < 0 or c.max() >= len(ref)):
            raise ParameterError(f"shape target file {p}: {b.type} cells refer to node {int(c.max())}, the file has "
                                 f"{len(ref)} nodes (a corrupt file)")
    types = [b.type for b in m.cells]
    vol = sorted({t for t in types if t in _VOLUME_3D or (planar and t in _VOLUME_2D)})
    if any(t in _VOLUME_3D for t in vol):
        vol = [t for t in vol if t in _VOLUME_3D]
    what = "deformed (points + displacement)" if key else "points"
    if not vol:  # a surface mesh (its cells) or a point cloud (every point)
        surf = _SURFACE_2D if planar else _SURFACE_3D
        kinds = sorted({t for t in types if t in surf})
        if not kinds:
            return pts, None, f"{len(pts)} {what} from {p.name} (a point cloud)"
        used = np.unique(np.concatenate([np.asarray(b.data).ravel() for b in m.cells if b.type in kinds]))
        tri = np.concatenate([_flat_simplices(pts, np.asarray(b.data), surf[b.type]) for b in m.cells
                              if b.type in kinds])
        return pts[used], tri, (f"surface mesh {p.name}: {len(used)} {what}, {len(tri)} flat "
                                f"{'triangles' if not planar else 'segments'} ({', '.join(kinds)})")
    if len(vol) > 1:
        raise ParameterError(f"shape target file {p}: mixes cell types {vol}; give one cell type")
    if key is None:
        raise ParameterError(f"shape target file {p}: is a volume mesh ({len(ref)} nodes, {vol[0]} cells) in its "
                             f"reference configuration (no 'displacement' point data); give a deformed surface "
                             f"or point cloud (e.g. a VTU written by jaxmorph, which carries the displacement)")
    jtype = FROM_MESHIO[vol[0]]
    cells = np.concatenate([np.asarray(b.data) for b in m.cells if b.type == vol[0]]).astype(np.int64)
    try:
        fac, _, _ = boundary_facets(cells, jtype)
    except MeshError as err:
        raise ParameterError(f"shape target file {p}: {err}") from None
    how = "whole boundary (no 'outer' facet set in the file)"
    if "facet:outer" in m.point_data:  # jaxmorph's solution files flag the facet-set nodes
        flag = np.asarray(m.point_data["facet:outer"]).ravel() > 0
        fac, how = fac[np.all(flag[fac], axis=1)], "'outer' facet set"
    elif any(k == "facet_set" or k.startswith("facet:") for k in m.cell_data):
        from jaxmorph.mesh import read_mesh

        try:
            mesh = read_mesh(p)
        except MeshError as err:
            raise ParameterError(f"shape target file {p}: {err}") from None
        if "outer" in mesh.facets:
            used = np.nonzero(np.bincount(cells.ravel(), minlength=len(ref)) > 0)[0]
            fac, how = used[np.asarray(mesh.facets["outer"])], "'outer' facet set"  # read_mesh drops unused points
    if not len(fac):
        raise ParameterError(f"shape target file {p}: its {how} has no facets")
    from jaxmorph.elements.reference import ELEMENTS

    nodes = np.unique(fac)
    tri = _flat_simplices(pts, fac, ELEMENTS[jtype].facet)
    return pts[nodes], tri, (f"{len(nodes)} deformed nodes, {len(fac)} facets of the {how} of the volume mesh "
                             f"{p.name} ({len(ref)} nodes)")


_MASK_SUFFIXES = (".npy", ".tif", ".tiff")


def _mask_surface(p: Path, voxel_size):
    """(points, triangles, note) of a segmented 3D mask (``.npy``, or a TIFF stack by tifffile):
    its boundary by marching cubes (scikit-image) at level ½ of the mask's 0/1 values, scaled by
    ``voxel_size`` (z, y, x order of the array's axes; one number for cubic voxels)."""
    input_file(p, "mask target file")
    try:
        if p.suffix.lower() == ".npy":
            a = np.load(p, allow_pickle=False)  # never unpickle: a mask file is data, not code
        else:
            try:
                import tifffile
            except ImportError:
                raise ParameterError(f"mask target file {p}: reading a TIFF stack needs tifffile: "
                                     f"pip install -e \".[imaging]\"") from None
            a = tifffile.imread(p)
    except ParameterError:
        raise
    except Exception as err:  # a corrupt or foreign file
        raise ParameterError(f"mask target file {p}: cannot be read ({type(err).__name__}: {err})") from None
    a = np.asarray(a)
    if a.ndim != 3:
        raise ParameterError(f"mask target file {p}: an array of shape {a.shape}; a 3D mask (z, y, x) is needed")
    if a.dtype.kind not in "biuf" or (a.dtype.kind == "f" and not np.all(np.isfinite(a))):
        raise ParameterError(f"mask target file {p}: values of type {a.dtype} (with NaN/inf?); a 0/1 mask is needed")
    m = a > 0
    if not m.any() or m.all():
        raise ParameterError(f"mask target file {p}: the mask is {'empty' if not m.any() else 'full'}: no surface")
    if voxel_size is None:
        raise ParameterError(f"mask target file {p}: give --voxel-size (the voxel's length in the model's unit; "
                             f"one number, or z,y,x)")
    vs = np.broadcast_to(np.asarray(voxel_size, dtype=float), (3,))
    if not np.all(np.isfinite(vs)) or np.any(vs <= 0):
        raise ParameterError(f"--voxel-size must be finite lengths > 0, got {voxel_size}")
    try:
        from skimage.measure import marching_cubes
    except ImportError:
        raise ParameterError(f"mask target file {p}: extracting its surface needs scikit-image: "
                             f"pip install -e \".[imaging]\"") from None
    padded = np.pad(m.astype(np.float32), 1)  # a closed surface where the mask touches the border
    verts, faces, _, _ = marching_cubes(padded, 0.5, spacing=tuple(vs))
    verts = (verts - vs) [:, ::-1]  # undo the padding; (z, y, x) -> (x, y, z)
    tri = verts[faces]
    return verts, tri, f"mask {p.name} {a.shape}: marching-cubes surface, {len(verts)} vertices, {len(faces)} triangles"


def _read_shape(path, dim: int | None = None, voxel_size=None):
    from jaxmorph.inverse.shape import shape_data

    p = Path(path)
    suffix = p.suffix.lower()
    tri = None
    if suffix in _POINT_SUFFIXES:
        pts, note = _table_points(p)
    elif suffix in _MASK_SUFFIXES:
        pts, tri, note = _mask_surface(p, voxel_size)
    else:
        pts, tri, note = _mesh_points(p)
    if pts.shape[1] < (dim or 2):
        raise ParameterError(f"shape target file {p}: {pts.shape[1]} coordinate column(s), need at least "
                             f"{dim or 2} (x,y{',z' if (dim or 2) == 3 else ''})")
    if pts.shape[1] > 3:
        raise ParameterError(f"shape target file {p}: {pts.shape[1]} coordinate columns, expected x,y[,z]")
    if dim == 2 and pts.shape[1] == 3:
        if np.any(pts[:, 2] != 0):
            raise ParameterError(f"shape target file {p}: 3D points (z ≠ 0) for a 2D model")
        pts = pts[:, :2]
    if dim == 3 and pts.shape[1] == 2:
        raise ParameterError(f"shape target file {p}: 2D points for a 3D model")
    return shape_data(pts, tri, note, source=f"shape target file {p}")


def read_shape(path, dim: int | None = None, voxel_size=None):
    """A shape target (:class:`~jaxmorph.inverse.shape.ShapeData`) from a file:

    * a point cloud: .csv / .txt / .xyz of x,y[,z] (an optional header row), equal weights;
    * a meshio-readable surface mesh (triangles, 2D: lines; quadratic ones cut flat at their
      midpoints), area-weighted;
    * a volume mesh with a ``displacement`` point field (jaxmorph's VTU outputs): its DEFORMED
      outer surface — the ``outer`` facet set of a jaxmorph mesh file, else the boundary facets.
      A volume mesh without a displacement is its reference configuration, not a shape target:
      refused;
    * a segmented 3D mask (.npy, .tif/.tiff with the ``[imaging]`` extra) with ``voxel_size``:
      its marching-cubes surface.

    ``dim``: the model's dimension (fewer columns, or z ≠ 0 for 2D, refused). Non-finite
    coordinates, fewer than d + 1 points, a flat or degenerate cloud and unreadable files are
    ParameterErrors naming the file."""
    return _read_shape(path, dim, voxel_size)
