"""``jaxmorph verify``: the thesis's chapter-3 verification, as a JSON list and a table."""

from __future__ import annotations

import time

from jaxmorph.errors import ParameterError
from jaxmorph.io.paths import prepare_output_dir
from jaxmorph.io.records import atomic_write_json, environment
from jaxmorph.scenarios.verification import ALL_CASES


def format_table(records: list[dict]) -> str:
    head = f"{'case':<52} {'quantity':<34} {'value':>14} {'expected':>12} {'rel_error':>10} {'tol':>8}  ok"
    lines = [head, "-" * len(head)]
    for r in records:
        tol = "-" if r["tol"] is None else f"{r['tol']:.0e}"
        lines.append(f"{r['case'][:52]:<52} {r['quantity'][:34]:<34} {r['value']:>14.8g} {r['expected']:>12.6g} "
                     f"{r['rel_error']:>10.2e} {tol:>8}  {'yes' if r['passed'] else 'FAIL'}")
    return "\n".join(lines)


def check_cases(cases=None) -> list[str]:
    """The verification cases to run (all by default); an unknown name is a ParameterError
    naming it and listing the known ones."""
    if not cases:
        return list(ALL_CASES)
    unknown = [c for c in cases if c not in ALL_CASES]
    if unknown:
        raise ParameterError(f"unknown verification case {unknown[0]!r}; known: {', '.join(ALL_CASES)}")
    return list(cases)


def run_verification(out_dir, cases=None, progress=print) -> list[dict]:
    """Run the verification cases (all by default), write ``out_dir/verify.json`` after each case
    (atomically, so a killed run keeps what finished), return the records. The case names and
    the output folder are checked before the first case runs (ParameterError)."""
    cases = check_cases(cases)
    out_dir = prepare_output_dir(out_dir)
    records: list[dict] = []
    timings = {}
    for name in cases:
        t0 = time.perf_counter()
        progress(f"[verify] {name} ...")
        recs = ALL_CASES[name]()
        timings[name] = time.perf_counter() - t0
        n_fail = sum(not r["passed"] for r in recs)
        progress(f"[verify] {name}: {len(recs)} records, {n_fail} failed, {timings[name]:.1f} s")
        records += recs
        atomic_write_json(out_dir / "verify.json", records)
    atomic_write_json(out_dir / "verify_run.json", dict(cases=list(timings), seconds=timings,
                                                         n_records=len(records),
                                                         n_failed=sum(not r["passed"] for r in records),
                                                         environment=environment()))
    return records
