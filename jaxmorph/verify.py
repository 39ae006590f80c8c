"""``jaxmorph verify``: the thesis's chapter-3 verification, as a JSON list and a table."""

from __future__ import annotations

from jaxmorph.errors import ParameterError
from jaxmorph.io.paths import prepare_output_dir
from jaxmorph.io.records import atomic_write_json, environment
from jaxmorph.scenarios.verification import ALL_CASES
from jaxmorph.study import Column, Study, Table, Task, sayer

TABLE = Table([
    Column("case", 52, lambda r: r["case"][:52], left=True),
    Column("quantity", 34, lambda r: r["quantity"][:34], left=True),
    Column("value", 14, lambda r: f"{r['value']:.8g}"),
    Column("expected", 12, lambda r: f"{r['expected']:.6g}"),
    Column("rel_error", 10, lambda r: f"{r['rel_error']:.2e}"),
    Column("tol", 8, lambda r: "-" if r["tol"] is None else f"{r['tol']:.0e}"),
    Column("ok", 0, lambda r: "yes" if r["passed"] else "FAIL", left=True, sep="  "),
])


def format_table(records: list[dict]) -> str:
    """One line per verification record: the measured and the exact value, the relative error
    and the tolerance it passed (or failed)."""
    return TABLE.format(records)


def check_cases(cases=None) -> list[str]:
    """The verification cases to run (all by default); an unknown name is a ParameterError
    naming it and listing the known ones."""
    if not cases:
        return list(ALL_CASES)
    unknown = [c for c in cases if c not in ALL_CASES]
    if unknown:
        raise ParameterError(f"unknown verification case {unknown[0]!r}; known: {', '.join(ALL_CASES)}")
    return list(cases)


def _n_failed(records: list[dict]) -> int:
    return sum(not r["passed"] for r in records)


def run_verification(out_dir, cases=None, progress=print) -> list[dict]:
    """Run the verification cases (all by default), write ``out_dir/verify.json`` after each case
    (atomically, so a killed run keeps what finished), return the records. The case names and
    the output folder are checked before the first case runs (ParameterError)."""
    cases = check_cases(cases)
    out_dir = prepare_output_dir(out_dir)
    say = sayer(progress)
    study = Study("verify", say=say, ok_of=lambda v: v["n_failed"] == 0)

    def run_case(task: Task) -> dict:
        recs = ALL_CASES[task.name]()
        return dict(records=recs, n_failed=_n_failed(recs))

    def after(done) -> None:
        last = done[-1]
        say(f"[verify] {last.name}: {len(last.values['records'])} records, {last.values['n_failed']} failed, "
            f"{last.seconds:.1f} s")
        atomic_write_json(out_dir / "verify.json", [r for d in done for r in d.values["records"]])

    done = study.run([Task(name, name) for name in cases], run_case, after)
    records = [r for d in done for r in d.values["records"]]
    atomic_write_json(out_dir / "verify_run.json", dict(cases=[d.name for d in done],
                                                         seconds={d.name: d.seconds for d in done},
                                                         n_records=len(records), n_failed=_n_failed(records),
                                                         environment=environment()))
    return records
