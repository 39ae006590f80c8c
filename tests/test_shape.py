"""Shape targets: the point-to-surface distance, its candidates and gradient, pose, target files
and refused inputs; recovery of growth from a target made on a finer mesh (inverse/shape.py)."""

from __future__ import annotations

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from jaxmorph.errors import ParameterError
from jaxmorph.inverse.shape import (point_simplex_sqdist, pose_transform, sample_surface, shape_data,
                                    surface_sqdist, transform_report)
from jaxmorph.mesh.surface import simplex_measures, subdivision, surface_map


# -- geometry ---------------------------------------------------------------------------------
def _grid_min_sqdist(p, tri, n=400):
    """Independent reference: the smallest squared distance to a dense barycentric grid."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    a, b = i[keep] / n, j[keep] / n
    q = tri[0] + a[:, None] * (tri[1] - tri[0]) + b[:, None] * (tri[2] - tri[0])
    return float(np.min(np.sum((q - p) ** 2, axis=1)))


def test_point_triangle_distance_matches_a_dense_grid():
    rng = np.random.default_rng(3)
    for _ in range(40):
        tri = rng.normal(size=(3, 3))
        p = rng.normal(size=3) * 2
        exact = float(point_simplex_sqdist(jnp.asarray(p), jnp.asarray(tri)))
        ref = _grid_min_sqdist(p, tri)
        edge = max(np.linalg.norm(tri[1] - tri[0]), np.linalg.norm(tri[2] - tri[0]))
        # the grid's points lie on the triangle: never closer than the exact distance, and within
        # one grid spacing of it
        assert exact <= ref + 1e-12
        assert np.sqrt(ref) - np.sqrt(exact) <= 2 * edge / 400


def test_point_segment_distance_2d():
    s = jnp.asarray([[0.0, 0.0], [2.0, 0.0]])
    for p, d in (([1.0, 1.5], 1.5), ([-3.0, 4.0], 5.0), ([2.0, 0.0], 0.0), ([5.0, -4.0], 5.0)):
        assert float(point_simplex_sqdist(jnp.asarray(p), s)) == pytest.approx(d * d, abs=1e-14)


def test_degenerate_triangle_uses_its_edges():
    tri = jnp.asarray([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])  # collinear: no plane
    assert float(point_simplex_sqdist(jnp.asarray([1.0, 1.0, 0.0]), tri)) == pytest.approx(1.0)


def _sphere_surface(n_theta=10, n_phi=20, r=1.0):
    """Flat triangles on a sphere of radius r (a closed surface)."""
    th = np.linspace(0, np.pi, n_theta + 1)
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    P = np.array([[r * np.sin(t) * np.cos(f), r * np.sin(t) * np.sin(f), r * np.cos(t)] for t in th for f in ph])
    tris = []
    for i in range(n_theta):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            c, d = a + n_phi, b + n_phi
            tris += [(a, c, b), (b, c, d)]
    T = P[np.asarray(tris)]
    meas, _ = simplex_measures(T)
    return T[meas > 1e-12]


def test_candidates_give_the_same_distance_as_every_simplex():
    T = _sphere_surface()
    rng = np.random.default_rng(0)
    p = rng.normal(size=(500, 3))
    p *= (rng.uniform(0.5, 1.6, size=(500, 1)) / np.linalg.norm(p, axis=1, keepdims=True))
    fast = np.asarray(surface_sqdist(jnp.asarray(p), jnp.asarray(T)))
    brute = np.asarray(jnp.min(point_simplex_sqdist(jnp.asarray(p)[:, None, :], jnp.asarray(T)[None]), axis=1))
    np.testing.assert_allclose(fast, brute, rtol=1e-12, atol=1e-15)


def test_blocked_distance_for_many_points(monkeypatch):
    import jaxmorph.inverse.distance as shape

    T = _sphere_surface(6, 12)
    p = sample_surface(T, 3000, 1) * 1.1
    full = np.asarray(surface_sqdist(jnp.asarray(p), jnp.asarray(T)))
    monkeypatch.setattr(shape, "BLOCK", 512)  # 3000 points in 6 blocks, the last one padded
    blocked = np.asarray(shape.surface_sqdist(jnp.asarray(p), jnp.asarray(T)))
    np.testing.assert_allclose(blocked, full, rtol=0, atol=1e-15)
    # the points were on the surface scaled by 1.1: distance ≈ 0.1 r (the chords lie inside)
    assert np.all(np.sqrt(full) > 0.05) and np.all(np.sqrt(full) < 0.2)


def test_subdivision_reproduces_flat_and_curved_facets():
    W, local = subdivision("tri6", 4)
    assert local.shape == (16, 3) and W.shape == (15, 6)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)  # partition of unity
    # a flat tri6 facet: sub-triangles tile it exactly
    nodes = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [1, 0, 0], [1, 0.5, 0], [0, 0.5, 0]], float)
    sm = surface_map(np.arange(6)[None], "tri6", 4)
    a, n = simplex_measures(np.asarray(sm.simplices(nodes)))
    assert a.sum() == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (16, 1)), atol=1e-14)  # same orientation
    # a curved facet (midpoints lifted onto a paraboloid): the flat chord triangle underestimates
    # the area; subdivision converges to the quadratic surface's area (O(k⁻²))
    curved = nodes.copy()
    curved[3:, 2] = 0.2
    areas = [simplex_measures(np.asarray(surface_map(np.arange(6)[None], "tri6", k).simplices(curved)))[0].sum()
             for k in (1, 2, 4, 8, 16)]
    errs = np.abs(np.diff(areas))
    assert areas[0] < areas[-1]
    assert errs[-1] < errs[-2] / 3 < errs[-3] / 9


def test_sample_surface_is_uniform_by_area():
    T = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1], [3, 0, 1], [0, 3, 1]]], float)
    p = sample_surface(T, 20000, 0)
    frac = np.mean(p[:, 2] > 0.5)
    assert frac == pytest.approx(9 / 10, abs=0.01)  # areas 0.5 and 4.5


# -- pose -------------------------------------------------------------------------------------------
def test_pose_transform_is_a_rotation_and_the_report_inverts_it():
    e = jnp.asarray([0.03, -0.05, 0.08, 1.0, -2.0, 0.5, np.log(1.02)])
    R, t, s = pose_transform(e, 3, "similarity", np.zeros(3))
    R = np.asarray(R)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # the rotation vector's angle
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) == pytest.approx(np.degrees(np.linalg.norm(e[:3])))
    c = np.array([1.0, 2.0, 3.0])
    rep = transform_report(e, 3, "similarity", c)
    H = np.asarray(rep["matrix"])
    p = np.array([0.3, -1.0, 2.0])
    Rc, tc, sc = pose_transform(e, 3, "similarity", c)
    expect = float(sc) * np.asarray(Rc) @ (p - c) + c + np.asarray(tc)
    np.testing.assert_allclose(H[:3, :3] @ p + H[:3, 3], expect, atol=1e-13)
    # smooth through the identity (the fit starts there)
    J = jax.jacfwd(lambda w: pose_transform(w, 3, "rigid", np.zeros(3))[0])(jnp.zeros(6))
    assert np.all(np.isfinite(np.asarray(J)))


# -- refused inputs ---------------------------------------------------------------------------------
@pytest.mark.parametrize("points, match", [
    (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), "at least 4"),
    (np.c_[np.random.default_rng(0).random((50, 2)), np.zeros(50)] @ np.array([[1, 0, 0], [0, 0.6, 0.8], [0, -0.8, 0.6]]),
     "lie on a plane"),
    (np.tile([[1.0, 2.0, 3.0]], (10, 1)), "coincide"),
    (np.vstack([np.random.default_rng(1).random((9, 3)), [[np.nan, 0, 0]]]), "non-finite"),
    (np.linspace(0, 1, 10)[:, None] * np.array([[1.0, 2.0]]), "lie on a line"),
])
def test_degenerate_targets_are_refused(points, match):
    with pytest.raises(ParameterError, match=match):
        shape_data(points)


def test_target_files_area_weights_and_refusals(tmp_path):
    import meshio

    from jaxmorph.inverse.targets import load_target

    # a surface mesh whose triangles differ in area: its points are weighted by their area share
    T = _sphere_surface(8, 16, r=5.0)
    P, idx = np.unique(T.reshape(-1, 3).round(12), axis=0, return_inverse=True)
    meshio.write(tmp_path / "s.vtu", meshio.Mesh(P, [("triangle", idx.reshape(-1, 3))]))
    kind, data, note = load_target(tmp_path / "s.vtu", dim=3)
    assert kind == "shape" and data.simplices is not None and "surface mesh" in note
    assert data.weights.mean() == pytest.approx(1.0)
    area = simplex_measures(data.simplices)[0]
    lumped = np.zeros(len(data.points))
    from scipy.spatial import cKDTree

    _, k = cKDTree(data.points).query(data.simplices.reshape(-1, 3))
    np.add.at(lumped, k, np.repeat(area / 3, 3))
    np.testing.assert_allclose(data.weights, lumped / lumped.mean())
    assert data.weights.min() < 0.5 * data.weights.max()  # the poles' small triangles weigh less
    # CSV point clouds: fewer rows than a shape needs, a flat cloud
    (tmp_path / "few.csv").write_text("x,y,z\n0,0,0\n1,0,0\n0,1,0\n")
    with pytest.raises(ParameterError, match="few.csv.*at least 4"):
        load_target(tmp_path / "few.csv", dim=3)
    rows = "\n".join(f"{a},{b},7.5" for a, b in np.random.default_rng(2).random((30, 2)))
    (tmp_path / "flat.csv").write_text("x,y,z\n" + rows + "\n")
    with pytest.raises(ParameterError, match="flat.csv.*plane"):
        load_target(tmp_path / "flat.csv", dim=3)
    (tmp_path / "nan.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n0 0 nan\n")
    with pytest.raises(ParameterError, match="nan.xyz.*non-finite"):
        load_target(tmp_path / "nan.xyz", dim=3)
    # a corrupt mesh: cells pointing past the nodes
    meshio.write(tmp_path / "bad.vtu", meshio.Mesh(P[:10], [("triangle", np.array([[0, 1, 40]]))]))
    with pytest.raises(ParameterError, match="bad.vtu"):
        load_target(tmp_path / "bad.vtu", dim=3)


def test_mask_target_by_marching_cubes(tmp_path):
    pytest.importorskip("skimage")
    from jaxmorph.inverse.targets import load_target

    # a voxelised ball of radius 10 voxels, voxel 0.5 µm: the surface's points lie near r = 5 µm
    z, y, x = np.mgrid[:32, :32, :32] - 15.5
    mask = (x ** 2 + y ** 2 + z ** 2 <= 10 ** 2).astype(np.uint8)
    np.save(tmp_path / "ball.npy", mask)
    kind, data, note = load_target(tmp_path / "ball.npy", dim=3, voxel_size=0.5)
    assert kind == "shape" and data.simplices is not None and "marching-cubes" in note
    r = np.linalg.norm(data.points - data.points.mean(axis=0), axis=1)
    assert abs(np.median(r) - 5.0) < 0.25
    with pytest.raises(ParameterError, match="--voxel-size"):
        load_target(tmp_path / "ball.npy", dim=3)
    np.save(tmp_path / "empty.npy", np.zeros((4, 4, 4)))
    with pytest.raises(ParameterError, match="empty"):
        load_target(tmp_path / "empty.npy", dim=3, voxel_size=1.0)
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(ParameterError, match="obj.npy.*cannot be read"):  # never unpickled
        load_target(tmp_path / "obj.npy", dim=3, voxel_size=1.0)


# -- fits on a test-sized stomach, targets made on a finer mesh ---------------------------------------
LAMBDA = {"left:lR": 0.95, "left:lh": 1.04, "left:lz": 1.10}  # no scenario of the project's
NAMES = list(LAMBDA)
ONES = {n: 1.0 for n in NAMES}


@pytest.fixture(scope="module")
def finer_surface():
    """The deformed outer surface (flat triangles on the quadratic facets) of the coarse stomach at
    LAMBDA: the target's mesh is finer than the model's (level1) below."""
    from jaxmorph.models import stomach3d

    m = stomach3d(resolution="coarse")
    u, st = m.solve(LAMBDA)
    assert bool(st.converged)
    f, ft = m.surface_facets
    return np.asarray(surface_map(f, ft, 4).simplices(np.asarray(m.deformed(LAMBDA, u))))


@pytest.fixture(scope="module")
def small():
    from jaxmorph.models import stomach3d

    return stomach3d(resolution="level1")


def _errors(rep):
    return np.array([rep["parameters"][n]["value"] / LAMBDA[n] - 1 for n in NAMES])


def test_shape_residual_gradient_matches_finite_differences(small, finer_surface):
    from jaxmorph.inverse.fit import WarmResidual, _as_residual
    from jaxmorph.inverse.params import parameter_vector

    data = shape_data(sample_surface(finer_surface, 300, 4))
    pv = parameter_vector(small, NAMES)
    res, _ = _as_residual(small, data, dict(align="rigid"))
    w = WarmResidual(small, pv, res)
    z = np.concatenate([np.asarray(pv.z_from({"left:lR": 0.97, "left:lh": 1.02, "left:lz": 1.06})),
                        [0.01, -0.02, 0.015, 0.02, -0.01, 0.03]])
    r0, u0 = w.evaluate(jnp.asarray(z))
    w.accept(jnp.asarray(z), u0)
    J = np.asarray(w.jacobian(jnp.asarray(z), u0))
    assert J.shape == (300, 9) and np.all(np.isfinite(J))
    h = 1e-5
    for j in range(9):
        e = np.zeros(9)
        e[j] = h
        rp, _ = w.evaluate(jnp.asarray(z + e))
        rm, _ = w.evaluate(jnp.asarray(z - e))
        fd = (np.asarray(rp) - np.asarray(rm)) / (2 * h)
        # every column, growth (through the implicit tangent) and pose alike
        assert np.max(np.abs(fd - J[:, j])) <= 1e-5 * np.max(np.abs(J[:, j])) + 1e-9, j


def test_finer_mesh_target_recovered_whatever_its_density(small, finer_surface):
    """A target made on a finer mesh at a λ of no scenario: sparse and dense uniform samples of
    its surface and the finer mesh's own triangles (area-weighted) give λ within 0.5 %, and the
    same λ within 0.2 %."""
    from jaxmorph.inverse.fit import fit

    V = finer_surface.reshape(-1, 3)
    P, inv = np.unique(V.round(9), axis=0, return_inverse=True)
    targets = {"600 points": shape_data(sample_surface(finer_surface, 600, 1)),
               "8000 points": shape_data(sample_surface(finer_surface, 8000, 2)),
               "the finer mesh": shape_data(P, P[inv.reshape(-1, 3)])}
    got = []
    for what, data in targets.items():
        rep = fit(small, data, NAMES, start=ONES, progress=None)
        assert rep["converged"], (what, rep["best"]["stop"])
        assert rep["total_solver_calls"] <= 30
        got.append(_errors(rep))
        assert np.max(np.abs(got[-1])) < 0.005, (what, got[-1])
    got = np.asarray(got)
    assert np.max(np.ptp(got, axis=0)) < 0.002, got  # the same λ from every density


@pytest.mark.slow
def test_cli_fit_of_a_rotated_shifted_target_with_rigid_pose(tmp_path, finer_surface):
    """`jaxmorph fit --align rigid` on a target in another pose (rotated 3°, shifted by a few µm):
    λ within 1 %, the pose recovered, exit 0, fit.json / VTU / figure written."""
    import json
    import subprocess
    import sys

    import meshio
    from scipy.spatial.transform import Rotation

    P = sample_surface(finer_surface, 2000, 7)
    R = Rotation.from_rotvec(np.radians(3.0) * np.array([0.2, 0.6, 0.77]) / np.linalg.norm([0.2, 0.6, 0.77]))
    c = P.mean(axis=0)
    Q = (P - c) @ R.as_matrix().T + c + np.array([2.0, -3.0, 1.5])
    np.savetxt(tmp_path / "t.csv", Q, delimiter=",", header="x,y,z", comments="")
    out = tmp_path / "fit"
    p = subprocess.run([sys.executable, "-m", "jaxmorph.cli", "fit", "--target", str(tmp_path / "t.csv"),
                        "--resolution", "level1", "--align", "rigid", "--start", "left:lR=1", "--start", "left:lh=1",
                        "--start", "left:lz=1", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    rep = json.loads((out / "fit.json").read_text())
    assert rep["converged"] and rep["shape"]["align"] == "rigid"
    assert rep["shape"]["model_surface"]["mirrored_across"] == []  # a half target: no mirror
    for n in NAMES:
        assert abs(rep["parameters"][n]["value"] / LAMBDA[n] - 1) < 0.01, (n, rep["parameters"][n])
    tr = rep["shape"]["transform"]
    assert abs(tr["rotation_degrees"] - 3.0) < 0.3
    H = np.asarray(tr["matrix"])
    assert np.max(np.abs(Q @ H[:3, :3].T + H[:3, 3] - P)) < 0.5  # back into the model's frame (µm)
    assert rep["shape"]["target_to_model"]["rms"] < 0.1 and rep["shape"]["sigma_estimated"] > 0
    surf = meshio.read(out / "fitted_surface.vtu")
    assert surf.point_data["distance_to_target"].shape == (len(surf.points),)
    tgt = meshio.read(out / "target.vtu")
    assert len(tgt.points) == 2000 and np.all(tgt.point_data["distance_to_model"] >= 0)
    assert (out / "shape_fit.png").stat().st_size > 0
    assert "pose (target -> model frame): rotation" in p.stdout


def test_noisy_target_with_its_sigma_converges(small, finer_surface):
    """Gaussian noise of 0.3 µm on every point, --sigma 0.3: the loss stops changing by more than
    the noise can tell (χ² units) and the fit is converged; σ's estimate finds the noise, and the
    noise does not move λ beyond the finer-mesh error."""
    from jaxmorph.inverse.fit import fit

    P = sample_surface(finer_surface, 3000, 11)
    noisy = P + np.random.default_rng(5).normal(scale=0.3, size=P.shape)
    rep = fit(small, shape_data(noisy), NAMES, start=ONES, progress=None, shape=dict(sigma=0.3))
    assert rep["converged"], rep["best"]["stop"]
    assert np.max(np.abs(_errors(rep))) < 0.005
    # the point-to-surface distance of noise of σ per coordinate is about σ (its normal part)
    assert 0.2 < rep["shape"]["sigma_estimated"] < 0.45
    assert all(rep["parameters"][n]["std"] is not None and rep["parameters"][n]["std"] > 0 for n in NAMES)


def test_cli_refuses_a_shape_target_the_fit_cannot_use(capsys, tmp_path):
    from jaxmorph.cli import main

    pts = tmp_path / "three.csv"
    pts.write_text("x,y\n0,0\n1,0\n0,1\n")  # a valid 2D shape, but 3 points for 5 coordinates
    rc = main(["fit", "--model", "bilayer2d", "--params", "lower:lR,lh", "--align", "rigid", "--target", str(pts),
               "--out", str(tmp_path / "f")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "3 points, fewer than the 5 coordinates" in err, err
    line = tmp_path / "line.csv"
    line.write_text("x,y\n" + "\n".join(f"{t},{2 * t + 1}" for t in np.linspace(0, 1, 20)) + "\n")
    rc = main(["fit", "--model", "bilayer2d", "--target", str(line), "--out", str(tmp_path / "g")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "line.csv" in err and "lie on a line" in err, err
    cloud = tmp_path / "cloud.csv"
    cloud.write_text("x,y\n" + "\n".join(f"{a},{b}" for a, b in np.random.default_rng(0).random((20, 2))) + "\n")
    rc = main(["fit", "--model", "bilayer2d", "--distance", "varifold", "--target", str(cloud), "--out",
               str(tmp_path / "h")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "varifold distance needs a target mesh" in err, err


def test_cli_2d_shape_fit_with_pose_writes_its_report(tmp_path):
    """`jaxmorph fit --model bilayer2d --align rigid`: a target made on a finer strip (24 × 2
    squares against the model's 12 × 2), rotated by 3° and shifted; λ recovered, the pose
    reported, fit.json / fitted_surface.vtu / target.vtu / shape_fit.png written."""
    import json
    import subprocess
    import sys

    import meshio

    from jaxmorph.models import bilayer2d

    lam = {"lower:lR": 1.05, "lower:lh": 1.12}
    fine = bilayer2d(n=24)
    u, st = fine.solve(lam)
    f, ft = fine.surface_facets
    P = sample_surface(np.asarray(surface_map(f, ft, 4).simplices(np.asarray(fine.deformed(lam, u)))), 400, 1)
    a = np.radians(3.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c = P.mean(axis=0)
    Q = (P - c) @ R.T + c + np.array([0.02, -0.01])
    np.savetxt(tmp_path / "t.csv", Q, delimiter=",", header="x,y", comments="")
    out = tmp_path / "fit"
    p = subprocess.run([sys.executable, "-m", "jaxmorph.cli", "fit", "--model", "bilayer2d", "--target",
                        str(tmp_path / "t.csv"), "--params", "lower:lR,lh", "--start", "lower:lR=1", "--start",
                        "lower:lh=1", "--align", "rigid", "--sigma", "0.001", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    rep = json.loads((out / "fit.json").read_text())
    assert rep["converged"]
    for n, v in lam.items():
        assert abs(rep["parameters"][n]["value"] / v - 1) < 0.005, (n, rep["parameters"][n])
    tr = rep["shape"]["transform"]
    assert abs(tr["rotation_degrees"] - 3.0) < 0.1 and set(tr["coordinates"]) == {
        "pose:rotation", "pose:translation_x", "pose:translation_y"}
    H = np.asarray(tr["matrix"])
    assert np.max(np.abs(Q @ H[:2, :2].T + H[:2, 2] - P)) < 2e-3
    assert rep["shape"]["sigma"] == 0.001 and rep["shape"]["target_to_model"]["rms"] < 2e-3
    surf = meshio.read(out / "fitted_surface.vtu")
    assert surf.point_data["distance_to_target"].shape == (len(surf.points),)
    assert len(meshio.read(out / "target.vtu").points) == 400
    assert (out / "shape_fit.png").stat().st_size > 0
    assert "pose (target -> model frame): rotation" in p.stdout
