"""The package's import rules, checked on its source with :mod:`ast` (``docs/architecture.md``).

- no import cycle between modules of ``invstat`` and ``invstat.criteria``, counting the imports
  inside functions as edges too (a function-level import only hides a cycle);
- no module imports another module's private names (``from x import _y``) or reads them as an
  attribute of an imported invstat module (``x._y``);
- no import inside a function, except lazy imports of heavy optional third-party libraries
  (:data:`LAZY_ALLOWED`);
- no arrow from a lower layer to a higher one (the layer table of ``docs/architecture.md``);
- the plug-ins in ``criteria/`` import only the public package ``invstat``.

:data:`KNOWN` lists today's violations in the folders being rewritten (``problem/``, ``batch/``,
``derivatives/``), each with why it is still there. It may only shrink: an entry that no longer
matches a violation fails the test too, so the list tightens as the violations are removed.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Source folder -> import name of the package it holds.
PACKAGES = {ROOT / "invstat": "invstat", ROOT / "criteria": "invstat.criteria"}

#: Third-party modules a function may import lazily: heavy optional native libraries, and
#: libraries only a few code paths need (a plain ``import invstat`` must not pay for them).
LAZY_ALLOWED = ("clarabel", "cvxpy", "trimesh", "manifold3d", "rtree", "matplotlib", "dask",
                "distributed", "pyarrow", "scipy.sparse", "scipy.interpolate", "pandas",
                "SALib")  # SALib: only Sobol indices need it, and it imports scipy.stats (0.6 s)

#: Layer of each module prefix (docs/architecture.md); the longest matching prefix decides.
LAYERS = {
    "invstat.errors": 0, "invstat.tolerances": 0, "invstat.io": 0, "invstat.result": 0,
    "invstat.condylar": 0, "invstat.arrays": 0,
    "invstat.validation": 0, "invstat.status": 0,
    "invstat.model": 1,
    "invstat.statics": 2,
    "invstat.problem": 3,
    "invstat.api": 4, "invstat.batch": 4, "invstat.derivatives": 4,
    "invstat.studies": 5, "invstat.mesh": 5, "invstat.personalise": 5,
    "invstat.output": 6,
    "invstat.cli": 7, "invstat.__main__": 7,
}
#: Modules outside the layers: the public package itself (it re-exports every layer) and the
#: deprecated flat aliases of invstat 0.1 (they point at every layer by design).
FACADES = ("invstat", "invstat.aliases")

#: Upward arrows between layers that are there by design decision still open, with the reason.
LAYER_EXCEPTIONS: dict[tuple[str, str], str] = {
    ("invstat.studies.bsso", "invstat.output.figures"):
        "BSSOStudy.write(figures=True) and CriterionComparison.write draw their figures; moving "
        "the drawing to output/ (or the study figures to studies/) changes those public methods",
    ("invstat.studies.compare", "invstat.output.figures"):
        "Comparison.plot (and Comparison.write) draw the comparison figure with the palette of "
        "output/figures.py, as BSSOStudy.write does; moving them changes public methods",
}

#: Known violations, each ``(kind, module, detail)`` with the reason it is still there. Only
#: the folders being rewritten in this round may appear here; the list is emptied as they are.
KNOWN: dict[tuple[str, str, str], str] = {
    # emptied by the one-path refactor: problem/, batch/ and derivatives/ go
    # through the compiled problem's public methods, with no import inside a function
}


# -- the module graph -------------------------------------------------------------------------
@dataclass(frozen=True)
class Import:
    """One imported module (or name) of a source module."""

    module: str  # the importing module
    target: str  # the imported module, resolved to a module of the package where possible
    names: tuple[str, ...]  # names taken from it (``from x import a, b``); () for ``import x``
    in_function: bool
    type_only: bool  # under ``if TYPE_CHECKING:``
    line: int


def _module_name(path: Path) -> str:
    for folder, pkg in PACKAGES.items():
        if path.is_relative_to(folder):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            return ".".join([pkg, *parts])
    raise ValueError(path)  # pragma: no cover


def _sources() -> dict[str, Path]:
    out = {}
    for folder in PACKAGES:
        for path in sorted(folder.rglob("*.py")):
            out[_module_name(path)] = path
    return out


SOURCES = _sources()


def _is_package(module: str) -> bool:
    return SOURCES.get(module, Path()).name == "__init__.py"


class _Visitor(ast.NodeVisitor):
    def __init__(self, module: str):
        self.module = module
        self.depth = 0
        self.type_only = 0
        self.imports: list[Import] = []
        self.aliases: dict[str, str] = {}  # local name -> invstat module it is bound to
        self.attributes: list[tuple[str, int]] = []  # dotted private attribute reads

    def _function(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_If(self, node: ast.If):
        test = ast.unparse(node.test)
        if test in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            self.type_only += 1
            for child in node.body:
                self.visit(child)
            self.type_only -= 1
            for child in node.orelse:
                self.visit(child)
        else:
            self.generic_visit(node)

    def _add(self, target: str, names: tuple[str, ...], line: int) -> None:
        self.imports.append(Import(self.module, target, names, self.depth > 0,
                                   self.type_only > 0, line))

    def visit_Import(self, node: ast.Import):
        for a in node.names:
            self._add(a.name, (), node.lineno)
            if a.name.startswith("invstat"):
                if a.asname:
                    self.aliases[a.asname] = a.name
                else:
                    self.aliases[a.name.split(".")[0]] = a.name.split(".")[0]

    def visit_ImportFrom(self, node: ast.ImportFrom):
        base = node.module or ""
        if node.level:
            pkg = self.module if _is_package(self.module) else self.module.rpartition(".")[0]
            for _ in range(node.level - 1):
                pkg = pkg.rpartition(".")[0]
            base = f"{pkg}.{base}" if base else pkg
        modules, names = [], []
        for a in node.names:
            sub = f"{base}.{a.name}"
            if sub in SOURCES:  # ``from package import module``
                modules.append(sub)
                self.aliases[a.asname or a.name] = sub
            else:
                names.append(a.name)
        for sub in modules:
            self._add(sub, (), node.lineno)
        if names or not modules:
            self._add(base, tuple(names), node.lineno)

    def visit_Attribute(self, node: ast.Attribute):
        chain = []
        cur: ast.expr = node
        while isinstance(cur, ast.Attribute):
            chain.append(cur.attr)
            cur = cur.value
        if isinstance(cur, ast.Name) and cur.id in self.aliases:
            mod = self.aliases[cur.id]
            for attr in reversed(chain):
                if f"{mod}.{attr}" in SOURCES:
                    mod = f"{mod}.{attr}"
                    continue
                if _private(attr) and mod != self.module:
                    self.attributes.append((f"{mod}.{attr}", node.lineno))
                break
            return  # the chain is done; do not visit its inner Attribute nodes again
        self.generic_visit(node)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


@dataclass
class ModuleInfo:
    imports: list[Import]
    private_attributes: list[tuple[str, int]]


def _parse() -> dict[str, ModuleInfo]:
    out = {}
    for module, path in SOURCES.items():
        v = _Visitor(module)
        v.visit(ast.parse(path.read_text("utf-8"), filename=str(path)))
        out[module] = ModuleInfo(v.imports, v.attributes)
    return out


GRAPH = _parse()


def _internal(target: str) -> bool:
    return target == "invstat" or target.startswith("invstat.")


def _top_package(target: str) -> str:
    return target.split(".")[0]


def _stdlib(target: str) -> bool:
    return _top_package(target) in sys.stdlib_module_names


# -- the checks -------------------------------------------------------------------------------
def _violations() -> Iterator[tuple[tuple[str, str, str], str]]:
    """Every violation as ``((kind, module, detail), where)``."""
    for module, info in GRAPH.items():
        where = str(SOURCES[module].relative_to(ROOT))
        for imp in info.imports:
            at = f"{where}:{imp.line}"
            if _internal(imp.target) and imp.target != module:
                for name in imp.names:
                    if _private(name):
                        yield ("private", module, f"{imp.target}.{name}"), at
            if imp.in_function and not imp.type_only:
                lazy = any(imp.target == m or imp.target.startswith(m + ".")
                           for m in LAZY_ALLOWED)
                if not lazy and imp.target != "__future__":
                    detail = imp.target if _internal(imp.target) else _top_package(imp.target)
                    yield ("function", module, detail), at
        for target, line in info.private_attributes:
            yield ("private", module, target), f"{where}:{line}"


def _layer(module: str) -> int | None:
    best = None
    for prefix, layer in LAYERS.items():
        if (module == prefix or module.startswith(prefix + ".")) and (
                best is None or len(prefix) > len(best[0])):
            best = (prefix, layer)
    return None if best is None else best[1]


def _edges(*, with_functions: bool = True) -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {m: set() for m in GRAPH}
    for module, info in GRAPH.items():
        for imp in info.imports:
            if imp.type_only or (imp.in_function and not with_functions):
                continue
            if imp.target in GRAPH and imp.target != module:
                edges[module].add(imp.target)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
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
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


#: Import cycles that exist only through function-level imports listed in KNOWN.
KNOWN_CYCLES: list[list[str]] = []


# -- tests ------------------------------------------------------------------------------------
def test_the_graph_sees_the_whole_package():
    """The checker parses every module (a test that checks nothing would pass too)."""
    assert {"invstat", "invstat.api", "invstat.model.model", "invstat.criteria.spring",
            "invstat.cli.app"} <= set(GRAPH)
    spring = {i.target for i in GRAPH["invstat.criteria.spring"].imports}
    assert {"invstat", "invstat.tolerances", "casadi"} <= spring


def test_no_import_cycle():
    """No cycle in the module graph, imports inside functions included (except the known
    cycles, which must still exist: remove them from KNOWN_CYCLES once broken)."""
    cycles = _cycles(_edges(with_functions=True))
    bad = [" <-> ".join(c) for c in cycles if c not in KNOWN_CYCLES]
    assert not bad, "import cycles: " + "; ".join(bad)
    assert all(c in cycles for c in KNOWN_CYCLES), "a known cycle is gone: update KNOWN_CYCLES"


def test_no_import_cycle_at_module_level():
    """Module-level imports alone form no cycle at all (no allow-list)."""
    assert _cycles(_edges(with_functions=False)) == []


def test_no_private_import_and_no_function_level_import():
    found = dict(_violations())
    new = {k: v for k, v in found.items() if k not in KNOWN}
    lines = [f"{where}: {kind} {detail}" for (kind, _, detail), where in sorted(
        new.items(), key=lambda kv: kv[1])]
    assert not new, ("cross-module private imports / imports inside functions:\n"
                     + "\n".join(lines))


def test_known_violations_only_shrink():
    """Every allow-listed violation still exists (remove the entry once it is fixed) and sits
    in a folder being rewritten."""
    found = dict(_violations())
    stale = sorted(k for k in KNOWN if k not in found)
    assert not stale, f"fixed, remove from KNOWN: {stale}"
    folders = ("invstat.problem.", "invstat.batch.", "invstat.derivatives.")
    assert all(m.startswith(folders) for (_, m, _) in KNOWN)


def test_no_arrow_from_a_lower_layer_to_a_higher_one():
    bad = []
    for module, info in GRAPH.items():
        lm = _layer(module)
        if lm is None:
            continue
        for imp in info.imports:
            lt = _layer(imp.target) if _internal(imp.target) else None
            if lt is not None and lt > lm and not imp.type_only:
                kind = "function" if imp.in_function else "module"
                if (kind, module, imp.target) in KNOWN or (module, imp.target) in \
                        LAYER_EXCEPTIONS:
                    continue
                bad.append(f"{SOURCES[module].relative_to(ROOT)}:{imp.line}: {module} "
                           f"(layer {lm}) imports {imp.target} (layer {lt})")
    assert not bad, "\n".join(bad)


def test_layer_exceptions_still_exist():
    """Remove an entry of LAYER_EXCEPTIONS once its arrow is gone."""
    arrows = {(m, i.target) for m, info in GRAPH.items() for i in info.imports}
    assert set(LAYER_EXCEPTIONS) <= arrows


def test_plugins_use_only_the_public_package():
    """Built-in criteria import ``invstat`` (and its public names), never its internals."""
    import invstat

    bad = []
    for module, info in GRAPH.items():
        if not module.startswith("invstat.criteria"):
            continue
        for imp in info.imports:
            if not _internal(imp.target):
                continue
            if imp.target == "invstat" and set(imp.names) <= set(invstat.__all__):
                continue
            if imp.target == "invstat.tolerances" and "tolerances" in invstat.__all__:
                continue
            bad.append(f"{module}:{imp.line} {imp.target} {imp.names}")
    assert not bad, bad


@pytest.mark.parametrize("source, kind, detail", [
    ("from invstat.problem.optimise import _face\n", "private", "invstat.problem.optimise._face"),
    ("from invstat import tolerances as tol\nx = tol._HIDDEN\n", "private",
     "invstat.tolerances._HIDDEN"),
    ("import invstat.problem.kkt\nx = invstat.problem.kkt._polish\n", "private",
     "invstat.problem.kkt._polish"),
    ("def f():\n    import json\n", "function", "json"),
    ("def f():\n    from invstat.api import solve\n", "function", "invstat.api"),
])
def test_the_checker_catches_each_kind(monkeypatch, source, kind, detail):
    """The checks fail on a module that breaks each rule."""
    v = _Visitor("invstat.model.fake")
    v.visit(ast.parse(source))
    monkeypatch.setitem(GRAPH, "invstat.model.fake", ModuleInfo(v.imports, v.attributes))
    monkeypatch.setitem(SOURCES, "invstat.model.fake", ROOT / "invstat" / "model" / "fake.py")
    assert ("invstat.model.fake" in {m for (_, m, _) in dict(_violations())})
    assert (kind, "invstat.model.fake", detail) in dict(_violations())


def test_the_checker_catches_a_cycle():
    edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(edges) == [["a", "b", "c"]]
