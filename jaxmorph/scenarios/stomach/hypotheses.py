"""The thirteen growth hypotheses of thesis section 4.3 (Figs. 4.11-4.23) and how a result is
classified against the thesis's verdicts.

Each hypothesis grows the LEFT endoderm and mesoderm by ``G = Q diag(λR, λh, λz) Qᵀ`` in the
cylindrical frame (e_R, e_h, e_z) of the tube; the right side has G = I. A bending angle is
"anticipated" when positive (left wall convex), "opposite" when negative, "none" within
±BEND_TOL_DEG; a left/right width ratio is "thinner"/"thicker" outside 1 ± WALL_TOL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from jaxmorph.errors import ParameterError
from jaxmorph.io.parse import parse_number, split_values

__all__ = ["BEND_TOL_DEG", "WALL_TOL", "Scenario", "SCENARIOS", "DEFAULT_SCENARIO", "resolve_scenario",
           "user_scenario", "as_scenario", "parse_lambdas", "bending_class", "wall_class", "agrees", "wall_agrees"]

#: |bending angle| below this counts as "no bending" when comparing with the thesis's verdicts
BEND_TOL_DEG = 1.0
#: a left/right width ratio within 1 ± this counts as "no change in thickness"
WALL_TOL = 0.03


# ----------------------------------------------------------------------------------------------
# the thirteen scenarios
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """A named growth hypothesis (left side (λR, λh, λz), right side G = I) and the thesis's verdict.

    ``thesis_bending``: "anticipated", "none", "opposite", "not-anticipated" (none or opposite) or
    "unknown"; ``thesis_wall``: the left/right endoderm width the caption reports ("thinner",
    "thicker" (whole wall), "not-thinner") or None.
    """

    name: str
    lambdas: tuple[float, float, float]
    verdict: str
    thesis_bending: str
    thesis_wall: str | None = None
    note: str = ""

    @property
    def mechanics_expectation(self) -> str:
        """The issue's a-priori expectation: anticipated where λz > 1, opposite where λz < 1,
        no bending where λz = 1."""
        lz = self.lambdas[2]
        return "anticipated" if lz > 1 + 1e-12 else "opposite" if lz < 1 - 1e-12 else "none"


_S = 1.2
_R = math.sqrt(1.2)
SCENARIOS: dict[str, Scenario] = {s.name: s for s in [
    Scenario("fig4.11", (_S, _S, _S), "slight bending in the biologically anticipated direction", "anticipated"),
    Scenario("fig4.12", (_S, 1.0, 1.0), "left wall thickens, no bending", "none", "thicker"),
    Scenario("fig4.13", (1.0, _S, 1.0), "extends dorsal-ventrally, no bending in the anticipated direction",
             "not-anticipated"),
    Scenario("fig4.14", (1.0, 1.0, _S), "bends left over to right (anticipated), but no radial thinning",
             "anticipated", "not-thinner"),
    Scenario("fig4.15", (_S, 1.0, 1 / _S), "right side crosses into the left: not consistent", "opposite",
             note="'crossing into the left' read as bending toward the left (opposite)"),
    Scenario("fig4.16", (_S, 1 / _S, 1.0), "(caption cut in the excerpt)", "unknown"),
    Scenario("fig4.17", (_S, 1 / _R, 1 / _R), "right side crosses into the left: not consistent", "opposite",
             note="'crossing into the left' read as bending toward the left (opposite)"),
    Scenario("fig4.18", (1.0, _S, 1 / _S), "bends opposite to the anticipated direction", "opposite"),
    Scenario("fig4.19", (1 / _S, _S, 1.0), "bends opposite, less than 4.18", "opposite"),
    Scenario("fig4.20", (1 / _R, _S, 1 / _R), "bends opposite", "opposite"),
    Scenario("fig4.21", (1.0, 1 / _S, _S), "anticipated direction (caption prints λR = 1.2, which would not "
             "conserve volume; λR = 1 used)", "anticipated"),
    Scenario("fig4.22", (1 / _S, 1.0, _S), "anticipated direction AND the thinner left wall of [Dav17]: best match",
             "anticipated", "thinner"),
    Scenario("fig4.23", (1 / _R, 1 / _R, _S), "anticipated direction", "anticipated"),
]}
DEFAULT_SCENARIO = "fig4.22"


def resolve_scenario(name: str) -> Scenario:
    """A scenario by name (``fig4.22``, ``4.22``, ``Fig4.22``); unknown names raise ParameterError."""
    key = str(name).strip().lower()
    if not key.startswith("fig"):
        key = "fig" + key
    if key not in SCENARIOS:
        raise ParameterError(f"unknown stomach3d scenario {name!r}; known: {', '.join(SCENARIOS)} "
                             "(or pass stretch ratios, e.g. --lambdas 1.0,1.0,1.2)")
    return SCENARIOS[key]


def user_scenario(lambdas: Sequence[float]) -> Scenario:
    """A scenario for an arbitrary (λR, λh, λz) triple (no thesis verdict)."""
    lam = tuple(float(v) for v in lambdas)
    if len(lam) != 3 or not all(np.isfinite(lam)) or not all(v > 0 for v in lam):
        raise ParameterError(f"need three finite positive stretch ratios λR, λh, λz, got {lambdas!r}")
    name = "lambdas_" + "_".join(f"{v:.6g}" for v in lam)
    return Scenario(name, lam, "(user-defined growth)", "unknown")


def as_scenario(scenario: "Scenario | str | Sequence[float]") -> Scenario:
    """A scenario given as itself, its name, or a (λR, λh, λz) triple."""
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str):
        return resolve_scenario(scenario)
    return user_scenario(scenario)


def parse_lambdas(text: str) -> tuple[float, float, float]:
    """'1.0,1.0,1.2' -> (1.0, 1.0, 1.2); each value a decimal number, a fraction such as 1/1.2 or
    sqrt(x) (:mod:`jaxmorph.io.parse`: read by a strict parser, never evaluated as code), finite
    and > 0. Anything else is a ParameterError naming the value."""
    parts = split_values(text)
    if len(parts) != 3:
        raise ParameterError(f"--lambdas needs three values λR,λh,λz, got {len(parts)} in {str(text)!r}")
    vals = []
    for name, p in zip(("λR", "λh", "λz"), parts):
        if not p:
            raise ParameterError(f"--lambdas {name}: empty value in {str(text)!r}")
        v = parse_number(p, f"--lambdas {name}")
        if not v > 0:
            raise ParameterError(f"--lambdas {name}: stretch ratio {p!r} must be > 0")
        vals.append(v)
    return tuple(vals)


# ----------------------------------------------------------------------------------------------
# classification
# ----------------------------------------------------------------------------------------------
def bending_class(angle_deg: float, tol: float = BEND_TOL_DEG) -> str:
    """"anticipated" (> tol), "opposite" (< −tol) or "none" for a bending angle in degrees."""
    return "anticipated" if angle_deg > tol else "opposite" if angle_deg < -tol else "none"


def wall_class(ratio: float, tol: float = WALL_TOL) -> str:
    """"thinner", "thicker" or "unchanged" for a left/right width ratio."""
    return "thinner" if ratio < 1 - tol else "thicker" if ratio > 1 + tol else "unchanged"


def agrees(thesis: str, model: str) -> bool | None:
    """Whether the model's bending class matches the thesis's (None: the thesis does not say)."""
    if thesis == "unknown":
        return None
    if thesis == "not-anticipated":
        return model in ("none", "opposite")
    return thesis == model


def wall_agrees(thesis_wall: str | None, ratios: dict) -> bool | None:
    """Whether the width ratios match the wall change the caption reports (None: it reports none)."""
    if thesis_wall is None:
        return None
    if thesis_wall == "thinner":
        return wall_class(ratios["endoderm"]) == "thinner"
    if thesis_wall == "not-thinner":
        return wall_class(ratios["endoderm"]) != "thinner"
    if thesis_wall == "thicker":
        return wall_class(ratios["wall"]) == "thicker"
    raise ValueError(thesis_wall)
