"""The ``jaxmorph`` command."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _enable_compilation_cache() -> None:
    """Persistent XLA cache so repeated CLI runs skip compilation (JAXMORPH_CACHE_DIR to move it)."""
    import jax

    cache = Path(os.environ.get("JAXMORPH_CACHE_DIR", Path.home() / ".cache" / "jaxmorph" / "xla"))
    try:
        cache.mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", str(cache))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except Exception as exc:  # a read-only home must not stop a run
        print(f"[jaxmorph] compilation cache disabled: {exc}", file=sys.stderr)


def _cmd_verify(args) -> int:
    from jaxmorph.verify import format_table, run_verification

    records = run_verification(args.out, cases=args.case or None)
    print(format_table(records))
    failed = [r for r in records if not r["passed"]]
    print(f"\n{len(records) - len(failed)}/{len(records)} records passed; written to {Path(args.out) / 'verify.json'}")
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxmorph", description="Differentiable morphoelasticity in JAX")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("verify", help="thesis chapter 3: verification against exact answers")
    v.add_argument("--out", default="out/verify", help="output folder (default: out/verify)")
    v.add_argument("--case", action="append", help="run only this case (repeatable)")
    v.set_defaults(func=_cmd_verify)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _enable_compilation_cache()
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
