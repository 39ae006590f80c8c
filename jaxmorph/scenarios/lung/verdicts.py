"""The thesis's verdicts on the lung-bud figures (5.11, 5.13, 5.15, 5.17, 5.18) against jaxmorph's runs.

Each figure's caption makes claims about the flux pattern, the tip's extension, its flattening
or shouldering, or the top-view aspect ratio; :func:`verdicts` reads the records of a
``jaxmorph lung --all`` sweep (cases 1–4 × L 10, 20, 30 µm × Φ 15, 5 µm) and says, per claim,
what jaxmorph gives and whether it agrees. Readings of the captions' words (assumed, exposed):

* "extension": tip extension > 0; "considerable extension" with single hot spots: the tip
  extends at least as far at the single-spot L as at the smallest L (ring or split);
* "perceptible flattening": the flattening index below ``1 − PERCEPTIBLE`` of its undeformed
  value (F/F_ref < 0.9: a tip 10 % less curved, relative to the cap's most curved point, than
  before growth), or a dip at the tip (lobe depth > 0);
* "some shouldering": F/F_ref < ``1 − SHOULDER_TOL`` in the plane of the cap's long axis (xz);
  F/F_ref moves by up to 1.4 % from the coarse to the fine mesh (case 4, L = 10 µm, p = 4;
  benchmarks/README.md);
* "much more" aspect-ratio change: |ΔAR(Φ = 5)| ≥ ``MUCH_MORE`` × |ΔAR(Φ = 15)|.

Rows whose runs are missing from the records are left out.
"""

from __future__ import annotations

from typing import Callable

__all__ = ["PERCEPTIBLE", "SHOULDER_TOL", "MUCH_MORE", "FIGURES", "verdicts", "format_verdicts"]

PERCEPTIBLE = 0.10
SHOULDER_TOL = 0.01
MUCH_MORE = 1.5
LS = (10.0, 20.0, 30.0)


def _by(records: list[dict]) -> dict:
    """(case, L, Φ) -> record, for the runs with the tip measures (mechanics run; apical axes: the
    thesis's bodies)."""
    return {(r["case"], float(r["L_um"]), float(r["thickness_um"])): r for r in records
            if r.get("axes_of", "apical") == "apical" and r.get("flattening_xz") is not None}


def _ratio(r: dict, plane: str = "xz") -> float:
    return r[f"flattening_{plane}"] / r[f"flattening_{plane}_ref"]


def _runs(by: dict, case: int, phi: float = 15.0):
    rs = [by.get((case, L, phi)) for L in LS]
    return None if any(r is None for r in rs) else rs


def _extension(by, case):
    """Single hot spots at large L extend the tip, at least as far as at the smallest L."""
    rs = _runs(by, case)
    if rs is None:
        return None
    pats = [r["flux_pattern"] for r in rs]
    tips = [r["tip_extension_um"] for r in rs]
    single = [t for p, t in zip(pats, tips) if p == "single spot"]
    ok = bool(single) and pats[0] != "single spot" and min(single) > 0 and min(single) >= tips[0]
    text = (f"L 10/20/30: {'/'.join(pats)}; tip {'/'.join(f'{t:+.2f}' for t in tips)} µm; "
            f"F/F_ref (xz) {'/'.join(f'{_ratio(r):.3f}' for r in rs)}")
    return ok, text


def _fig511(by):
    rs = _runs(by, 1)
    if rs is None:
        return None
    pats = [r["flux_pattern"] for r in rs]
    flat = [_ratio(r) for r in rs]
    dip = max(max(r["lobe_depth_xz_um"], r["lobe_depth_yz_um"]) for r in rs)
    ok = (pats[0] == "ring" and pats[2] == "single spot" and all(r["tip_extension_um"] > 0 for r in rs)
          and min(flat) >= 1 - PERCEPTIBLE and dip == 0.0)
    tips = "/".join(f"{r['tip_extension_um']:+.2f}" for r in rs)
    text = (f"L 10/20/30: {'/'.join(pats)}; tip {tips} µm; F/F_ref {'/'.join(f'{f:.3f}' for f in flat)}, lobe depth {dip:.2f} µm")
    return ok, text


def _fig517(by):
    rs = _runs(by, 4)
    if rs is None:
        return None
    ok_ext, text = _extension(by, 4)
    flat = [_ratio(r) for r in rs]
    ok = ok_ext and rs[0]["flux_pattern"] == "split" and max(flat) < 1 - SHOULDER_TOL
    return ok, text


def _fig518(by):
    ratios = []
    for case in (2, 3, 4):
        for L in LS:
            thick, thin = by.get((case, L, 15.0)), by.get((case, L, 5.0))
            if thick is None or thin is None:
                return None
            ratios.append((abs(thin["aspect_ratio_change"]) / abs(thick["aspect_ratio_change"]), case, L))
    lo = min(ratios)
    ok = lo[0] >= MUCH_MORE
    text = (f"ΔAR(Φ 5) / ΔAR(Φ 15) in magnitude ≥ {lo[0]:.2f} over cases 2-4 × L 10-30 (least: case {lo[1]}, "
            f"L {lo[2]:g}); case 4, L 20: {100 * by[(4, 20.0, 5.0)]['aspect_ratio_change']:+.2f} % vs "
            f"{100 * by[(4, 20.0, 15.0)]['aspect_ratio_change']:+.2f} %")
    return ok, text


def _gl18_flattening(by):
    rows = []
    for case in (1, 2, 3, 4):
        rs = _runs(by, case)
        if rs is None:
            return None
        rows.append((case, rs[0]["flux_pattern"], _ratio(rs[0]), _ratio(rs[2])))
    ok = all(p != "single spot" and f10 < f30 for _, p, f10, f30 in rows)
    text = "F/F_ref at L 10 vs 30: " + "; ".join(f"case {c} ({p}) {a:.3f} vs {b:.3f}" for c, p, a, b in rows)
    return ok, text


def _gl18_splitting(by):
    split = [r for r in by.values() if r["flux_pattern"] == "split"]
    if not split:
        return None
    dip = max(max(r["lobe_depth_xz_um"], r["lobe_depth_yz_um"]) for r in split)
    return dip > 0, f"largest lobe depth over the {len(split)} split runs: {dip:.2f} µm"


#: (key, figure, case, what the thesis says, check(by) -> (agrees, jaxmorph text) | None, note)
FIGURES: list[tuple[str, str, str, str, Callable, str]] = [
    ("5.11", "5.11", "1, Φ 15", "large L: circular flux, extension towards the pleura; small L: annular flux, "
     "extension but no perceptible flattening", _fig511,
     "the ring flattens the tip a little, less than the 10 % reading of 'perceptible' (a stricter reading "
     "would flag it); no dip"),
    ("5.13", "5.13", "2, Φ 15", "single hot spots (large L) give considerable extension towards the pleura",
     lambda by: _extension(by, 2), ""),
    ("5.15", "5.15", "3, Φ 15", "single hot spots (higher L) show considerable extension towards the pleura",
     lambda by: _extension(by, 3), ""),
    ("5.17", "5.17", "4, Φ 15", "flux as in [GL18] (split at small L); extension with single hot spots; some "
     "shouldering with all L", _fig517,
     "shouldering read in the long-axis (xz) profile, relative to the undeformed ellipsoidal cap, which is "
     "shouldered before growth (F_ref < 0.6)"),
    ("5.18", "5.18", "2-4", "Φ = 5 µm changes the top-view aspect ratio much more than Φ = 15 µm", _fig518, ""),
    ("GL18-flattening", "[GL18]", "1-4, Φ 15", "hypothesis: a ring or split flux flattens the tip", _gl18_flattening,
     "tested by the thesis, not claimed by it"),
    ("GL18-splitting", "[GL18]", "1-4", "hypothesis: a split flux splits the tip (two lobes)", _gl18_splitting,
     "one growth step on the initial shape: the split flux flattens the tip but raises no lobes "
     "(iterated growth: --growth-steps)"),
]


def verdicts(records: list[dict]) -> list[dict]:
    """One row per figure claim that the records cover: key, figure, case, thesis, jaxmorph (the
    numbers), agrees (bool), note."""
    by = _by(records)
    rows = []
    for key, fig, case, thesis, check, note in FIGURES:
        got = check(by)
        if got is not None:
            rows.append(dict(key=key, figure=fig, case=case, thesis=thesis, jaxmorph=got[1], agrees=bool(got[0]),
                             note=note))
    return rows


def format_verdicts(rows: list[dict]) -> str:
    """Plain-text lines: figure, agrees, the thesis's words, jaxmorph's numbers."""
    out = []
    for r in rows:
        fig = r["figure"] if r["figure"].startswith("[") else f"Fig. {r['figure']}"
        out.append(f"  {fig:<9} case {r['case']:<9} {'agrees' if r['agrees'] else 'DIFFERS'}: {r['thesis']}")
        out.append(f"  {'':<24} jaxmorph: {r['jaxmorph']}")
    return "\n".join(out)
