"""The shape of the tree (README "Layout"): layers that only point down, no import cycle, modules
that can be read in one sitting, and every package in the wheel.

The imports are read from the source (``ast``), function-level imports included, so a deferred
import cannot hide an upward arrow."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 450

#: bottom to top; a module may import from its own rank or below. ``inverse/`` installs as
#: ``jaxmorph.inverse``; the root package ``jaxmorph`` is the facade on top.
RANKS = [
    ["errors", "compilation_cache", "malloc", "io", "arrays"],
    ["elements"],
    ["mesh"],
    ["materials", "growth", "constraints"],
    ["solve", "settings"],
    ["solid", "shell", "transport", "fields", "element_problem"],
    ["metrics", "plot", "study", "model"],
    ["scenarios"],
    ["models"],
    ["verify", "cli", "cli_args", "cli_errors", "cli_solve", "inverse"],
]
RANK = {name: r for r, names in enumerate(RANKS) for name in names}


def _modules() -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package ``__init__``)."""
    mods = {}
    for top in ("jaxmorph", "inverse"):
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[0] == "inverse":
                parts = ["jaxmorph"] + parts
            is_pkg = parts[-1] == "__init__"
            mods[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return mods


def _imports(mods) -> dict[str, set[str]]:
    """Module -> the jaxmorph modules it imports (``from pkg import name`` counts as pkg.name
    where that is a module, else as pkg)."""
    edges: dict[str, set[str]] = {}
    for name, (path, is_pkg) in mods.items():
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        out = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            for t in targets:
                t = "jaxmorph." + t if t == "inverse" or t.startswith("inverse.") else t
                if t.split(".")[0] == "jaxmorph" and t != name:
                    while t not in mods:  # `import jaxmorph.a.b` names a module; keep what exists
                        t = t.rsplit(".", 1)[0]
                    out.add(t)
        edges[name] = out
    return edges


def _rank(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return len(RANKS)  # the root package: the facade
    return RANK[parts[1]]


def test_every_room_has_a_floor():
    tops = {m.split(".")[1] for m in _modules() if "." in m}
    assert tops <= set(RANK), f"modules outside the layer table: {sorted(tops - set(RANK))}"


def test_layers_only_point_down():
    up = [f"{a} (layer {_rank(a)}) imports {b} (layer {_rank(b)})"
          for a, targets in _imports(_modules()).items() for b in sorted(targets) if _rank(b) > _rank(a)]
    assert not up, "upward imports:\n" + "\n".join(up)


def test_no_import_cycle():
    edges = _imports(_modules())
    # Tarjan's strongly connected components: any component of two or more modules is a cycle
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_modules_fit_one_sitting():
    long = {str(p.relative_to(ROOT)): n for p, _ in _modules().values()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_every_package_is_installed():
    """An explicit package list (``inverse/`` maps to ``jaxmorph.inverse``): a new subpackage
    missing from it would be absent from a wheel, though an editable install still finds it."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    packages = {m for m, (_, is_pkg) in _modules().items() if is_pkg}
    assert listed == packages, f"missing {sorted(packages - listed)}, extra {sorted(listed - packages)}"
    assert cfg["package-dir"] == {"jaxmorph.inverse": "inverse"}


def _is_hook(func) -> bool:
    """A documented optional hook: a body of only a docstring, ``pass`` or ``return <literal>``."""
    import inspect
    import textwrap

    try:
        body = ast.parse(textwrap.dedent(inspect.getsource(func))).body[0].body
    except (OSError, TypeError):
        return False
    body = [s for s in body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
    return all(isinstance(s, ast.Pass) or (isinstance(s, ast.Return) and (
        s.value is None or isinstance(s.value, (ast.Constant, ast.Dict, ast.List, ast.Tuple))
        and not any(isinstance(n, ast.Name) for n in ast.walk(s.value)))) for s in body)


def test_no_concrete_method_is_overridden():
    """A subclass fills abstract methods and optional hooks; it never replaces a base class's
    working code (the base's behaviour would then depend on which subclass it is)."""
    import importlib
    import inspect

    bad = []
    for name in sorted(_modules()):
        for cname, cls in vars(importlib.import_module(name)).items():
            if not inspect.isclass(cls) or cls.__module__ != name:
                continue
            for attr, obj in vars(cls).items():
                if attr.startswith("__") or not (callable(obj) or isinstance(obj, property)):
                    continue
                base = next((b for b in cls.__mro__[1:] if attr in vars(b)), None)
                if base is None or not base.__module__.startswith("jaxmorph"):
                    continue
                f = vars(base)[attr]
                f = f.fget if isinstance(f, property) else f
                if not getattr(f, "__isabstractmethod__", False) and not _is_hook(f):
                    bad.append(f"{name}.{cname}.{attr} overrides {base.__module__}.{base.__qualname__}.{attr}")
    assert not bad, "\n".join(bad)
