"""Quadrature rules on the reference triangle {x, y ≥ 0, x + y ≤ 1} and tetrahedron.

Weights sum to the reference measure (1/2 for the triangle, 1/6 for the tetrahedron).
"""

from __future__ import annotations

import numpy as np


def _tri(degree: int) -> tuple[np.ndarray, np.ndarray]:
    if degree <= 1:
        return np.array([[1 / 3, 1 / 3]]), np.array([0.5])
    if degree == 2:
        p = np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3]])
        return p, np.full(3, 1 / 6)
    if degree <= 4:  # Dunavant's 6-point rule, exact to degree 4
        a, b = 0.445948490915965, 0.091576213509771
        wa, wb = 0.223381589678011, 0.109951743655322
        p = np.array([[a, a], [1 - 2 * a, a], [a, 1 - 2 * a], [b, b], [1 - 2 * b, b], [b, 1 - 2 * b]])
        return p, 0.5 * np.array([wa, wa, wa, wb, wb, wb])
    raise ValueError(f"no triangle rule of degree {degree} (have 1, 2, 4)")


def _tet(degree: int) -> tuple[np.ndarray, np.ndarray]:
    if degree <= 1:
        return np.array([[0.25, 0.25, 0.25]]), np.array([1 / 6])
    if degree == 2:
        a, b = 0.5854101966249685, 0.1381966011250105
        p = np.array([[b, b, b], [a, b, b], [b, a, b], [b, b, a]])
        return p, np.full(4, 1 / 24)
    if degree == 3:  # Keast 5-point rule has a negative weight; use the 11-point degree-4 rule
        degree = 4
    if degree == 4:  # Keast's 11-point rule, exact to degree 4
        a, b = 0.0714285714285714285, 0.785714285714285714
        c, d = 0.399403576166799219, 0.100596423833200785
        p = [[0.25, 0.25, 0.25], [b, a, a], [a, b, a], [a, a, b], [a, a, a]]
        w = [-0.01315555555555555556, 0.007622222222222222222, 0.007622222222222222222,
             0.007622222222222222222, 0.007622222222222222222]
        for q in ([c, c, d], [c, d, c], [c, d, d], [d, c, c], [d, c, d], [d, d, c]):
            p.append(q)
            w.append(0.02488888888888888889)
        return np.array(p), np.array(w)
    raise ValueError(f"no tetrahedron rule of degree {degree} (have 1, 2, 4)")


def quadrature(shape: str, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (Q, dim) and weights (Q,) of a rule exact for polynomials of ``degree``.

    ``shape`` is ``"triangle"`` or ``"tetrahedron"``.
    """
    if shape == "triangle":
        return _tri(degree)
    if shape == "tetrahedron":
        return _tet(degree)
    raise ValueError(f"unknown reference shape {shape!r}")
