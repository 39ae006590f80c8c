"""A :class:`~jaxmorph.mesh.Mesh` from what a reader found: the cell blocks checked against the
points, regions and facet sets from jaxmorph tags or from other tools' integer tags (gmsh
physical groups, FEniCSx meshtags, ``cell_tags`` …), unused points dropped."""

from __future__ import annotations

import warnings

import numpy as np

from jaxmorph.errors import MeshError, MeshWarning
from jaxmorph.mesh.io.formats import MAIN_ORDER, NODES
from jaxmorph.mesh.mesh import CELL_TYPES, Mesh
from jaxmorph.mesh.topology import MESHIO_NAMES

__all__ = ["assemble", "integers"]

#: cell data that hold set tags whatever their dtype; other integer arrays are tried too
_KNOWN_TAGS = ("gmsh:physical", "cell_tags", "CellEntityIds", "medit:ref")
_NOT_TAGS = ("gmsh:geometrical",)  # where gmsh meshed a cell (entity id), not a physical group
_MAX_TAGS = 256  # more values in an array of another name: an id per cell, not set tags


def integers(a):
    """One integer per row of ``a`` (ints, or floats of integer value), else None."""
    a = np.asarray(a).reshape(len(a), -1)
    if a.shape[1] != 1 or a.dtype.kind not in "iuf":
        return None
    a = a[:, 0]
    if a.dtype.kind == "f" and not np.all(np.isfinite(a) & (a == np.round(a))):
        return None
    return a.astype(np.int64)


def assemble(path, points, blocks, cell_data, field, sets) -> Mesh:
    """The Mesh of ``points`` (N, 2|3) and cell ``blocks`` [(type, (n, k) nodes)] with per-block
    ``cell_data``, ``field`` data and XDMF tag ``sets`` [(kind, name, rows)]; MeshError naming
    ``path`` for anything inconsistent."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise MeshError(f"mesh file {path}: points of shape {points.shape}, expected (N, 2) or (N, 3)")
    N = points.shape[0]
    types = {t for t, _ in blocks}
    main = next((t for t in MAIN_ORDER if t in types), None)
    if main is None:
        raise MeshError(f"mesh file {path}: holds no triangle or tetrahedron cells (found {sorted(types)})")
    dim = CELL_TYPES[main][0]
    if any(t in types for t in MAIN_ORDER if t != main and CELL_TYPES[t][0] == dim):
        raise MeshError(f"mesh file {path}: mixes linear and quadratic {dim}D cells ({sorted(types)})")
    ftype = CELL_TYPES[main][2]
    for what, t, c in [(f"{MESHIO_NAMES[t]} block {i}", t, c) for i, (t, c) in enumerate(blocks)
                       if t in (main, ftype)] + [(f"set {n!r}", main if k == "cells" else ftype, c)
                                                 for k, n, c in sets]:
        if c.ndim != 2 or c.shape[1] != NODES[t] or (c.size and c.dtype.kind not in "iu"):
            raise MeshError(f"mesh file {path}: {what}: node indices of shape {c.shape} and dtype "
                            f"{c.dtype}, expected integers of shape (n, {NODES[t]})")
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
    kf = NODES[ftype]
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
        arrays = [integers(a) if known or np.asarray(a).dtype.kind in "iu" else None for a in cell_data[key]]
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
