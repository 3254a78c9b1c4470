"""The import graph of ``ptp_drake/``: no import cycle, no import from a lower layer to a higher one.

The layers are the table of docs/architecture.md (parsed here, so the document and the test cannot drift).
Every import of a ``ptp_drake`` module counts: module-level, inside a function (a lazy import hides a
cycle until the function runs) and under ``if TYPE_CHECKING``. Relative imports are resolved, and
``from pkg import name`` is an import of ``pkg.name`` when that is a submodule, of ``pkg`` otherwise.

A package's ``__init__`` importing its own submodules is not a cycle by itself: importing ``pkg.sub`` runs
``pkg/__init__.py`` first, but that implicit import is not an edge of the graph (it is checked apart: a
package sits at or below the layer of each of its modules). ``pkg.sub`` importing ``pkg`` back is an edge.
"""

from __future__ import annotations

import ast
import dataclasses as dc
import json
import re
import subprocess
import sys
import textwrap
from collections import deque
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "ptp_drake"
ARCHITECTURE = ROOT / "docs" / "architecture.md"


@dc.dataclass(frozen=True)
class Import:
    """One import of a package module: who, what, where, and how (``module``, ``function``, ``type-checking``)."""

    importer: str
    imported: str
    path: str
    line: int
    kind: str


def module_files(root: Path, package: str = PACKAGE) -> dict[str, Path]:
    """Dotted name -> file of every module of ``package`` under ``root`` (``pkg/__init__.py`` is ``pkg``)."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _walk(node: ast.AST, kind: str = "module"):
    """(import node, kind) for every import under ``node``; the kind of the innermost enclosing context."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.Import, ast.ImportFrom)):
            yield child, kind
            continue
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            yield from _walk(child, "function")
        elif isinstance(child, ast.If) and _is_type_checking(child.test):
            for stmt in child.body:
                yield from _walk(ast.Module(body=[stmt], type_ignores=[]), "type-checking")
            for stmt in child.orelse:
                yield from _walk(ast.Module(body=[stmt], type_ignores=[]), kind)
        else:
            yield from _walk(child, kind)


def _targets(name: str, is_package: bool, node: ast.Import | ast.ImportFrom, modules) -> list[str]:
    """Modules of the package that ``node`` (in module ``name``) imports."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name == PACKAGE or a.name.startswith(PACKAGE + ".")]
    if node.level:
        base = name.split(".") if is_package else name.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    if source != PACKAGE and not source.startswith(PACKAGE + "."):
        return []
    return [f"{source}.{a.name}" if f"{source}.{a.name}" in modules else source for a in node.names]


def collect_imports(root: Path = ROOT, package: str = PACKAGE) -> list[Import]:
    """Every import of a module of ``package`` by a module of ``package``, self-imports left out."""
    modules = module_files(root, package)
    out = []
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        for node, kind in _walk(tree):
            for target in _targets(name, path.name == "__init__.py", node, modules):
                if target != name:
                    out.append(Import(name, target, str(path.relative_to(root)), node.lineno, kind))
    return out


def import_graph(imports: list[Import]) -> dict[str, dict[str, Import]]:
    """importer -> {imported: its first import}."""
    graph: dict[str, dict[str, Import]] = {}
    for imp in imports:
        graph.setdefault(imp.importer, {}).setdefault(imp.imported, imp)
    return graph


def strongly_connected(graph: dict[str, dict[str, Import]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, {}))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, {})))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return sorted(out)


def cycle_chain(component: list[str], graph: dict[str, dict[str, Import]]) -> str:
    """A shortest cycle through the component's first module, as ``a (a.py:3) -> b (b.py:7) -> a``."""
    start, members = component[0], set(component)
    parent: dict[str, str] = {}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph.get(v, {})):
            if w not in members or w in parent:
                continue
            parent[w] = v
            if w == start:
                queue.clear()
                break
            queue.append(w)
    chain = [start]
    while len(chain) == 1 or chain[-1] != start:
        chain.append(parent[chain[-1]])
    chain.reverse()
    steps = []
    for a, b in zip(chain, chain[1:]):
        imp = graph[a][b]
        steps.append(f"{a} ({imp.path}:{imp.line}, {imp.kind})")
    return " -> ".join(steps + [start])


@dc.dataclass(frozen=True)
class Layer:
    """One row of the layer table."""

    number: int
    name: str
    entries: tuple[str, ...]


def layer_table(text: str) -> list[Layer]:
    """The rows of the table under ``## Layers``: ``| number | name | `entry`, `entry` ... | ... |``.

    An entry is a path under ``ptp_drake/``: a file (``sensing/detect.py``, ``arm/__init__.py``) or a
    directory ending in ``/`` (every module under it, its ``__init__`` included).
    """
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].isdigit():
            rows.append(Layer(int(cells[0]), cells[1], tuple(re.findall(r"`([^`]+)`", cells[2]))))
    return rows


def entry_matches(entry: str, module: str) -> bool:
    """True if the table entry ``entry`` covers the dotted module name ``module``."""
    rel = module.split(".")[1:]
    if entry.endswith("/"):
        return rel[: len(entry.rstrip("/").split("/"))] == entry.rstrip("/").split("/")
    parts = entry.removesuffix(".py").split("/")
    if parts[-1] == "__init__":
        parts.pop()
    return rel == parts


def layers_of(modules, table: list[Layer]) -> dict[str, Layer]:
    """module -> its layer; AssertionError for a module in no row, or in more than one."""
    out, problems = {}, []
    for m in modules:
        hits = [(row, e) for row in table for e in row.entries if entry_matches(e, m)]
        if len(hits) != 1:
            problems.append(f"{m}: " + ("in no layer" if not hits else "in " + ", ".join(e for _, e in hits)))
        else:
            out[m] = hits[0][0]
    assert not problems, "docs/architecture.md, ## Layers: every module in exactly one entry:\n" + "\n".join(problems)
    return out


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    return collect_imports()


@pytest.fixture(scope="module")
def layers() -> dict[str, Layer]:
    return layers_of(module_files(ROOT), layer_table(ARCHITECTURE.read_text()))


def _label(layer: Layer) -> str:
    return f"layer {layer.number} {layer.name}"


# --- the analyser on a package made here, whose cycles are known -------------------------------------------

PLANTED = {
    "__init__.py": "",
    "a.py": "from .b import f\n",
    "b.py": "import os\n\n\ndef f():\n    from . import c\n",
    "c.py": "from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    from ptp_drake.a import X\n",
    "d.py": "import ptp_drake.pkg.sub as s\nfrom ptp_drake import pkg\n",
    "pkg/__init__.py": "from .sub import g\n",
    "pkg/sub.py": "from ..a import X\n",
    "pkg2/__init__.py": "from .sub import g\n",
    "pkg2/sub.py": "from . import h\n",
}


def _plant(root: Path) -> None:
    for rel, text in PLANTED.items():
        path = root / PACKAGE / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_analyser_on_a_planted_package(tmp_path):
    """Lazy and TYPE_CHECKING imports are edges, ``from . import c`` is ``c``, a re-exporting __init__ is no cycle."""
    _plant(tmp_path)
    graph = import_graph(collect_imports(tmp_path))
    edges = {(a, b, imp.kind) for a, out in graph.items() for b, imp in out.items()}
    p = PACKAGE
    assert edges == {
        (f"{p}.a", f"{p}.b", "module"),
        (f"{p}.b", f"{p}.c", "function"),
        (f"{p}.c", f"{p}.a", "type-checking"),
        (f"{p}.d", f"{p}.pkg.sub", "module"),
        (f"{p}.d", f"{p}.pkg", "module"),
        (f"{p}.pkg", f"{p}.pkg.sub", "module"),
        (f"{p}.pkg.sub", f"{p}.a", "module"),
        (f"{p}.pkg2", f"{p}.pkg2.sub", "module"),
        (f"{p}.pkg2.sub", f"{p}.pkg2", "module"),  # h is not a module: an import of the package itself
    }
    components = strongly_connected(graph)
    assert components == [[f"{p}.a", f"{p}.b", f"{p}.c"], [f"{p}.pkg2", f"{p}.pkg2.sub"]]
    assert cycle_chain(components[0], graph) == (
        f"{p}.a ({p}/a.py:1, module) -> {p}.b ({p}/b.py:5, function) -> {p}.c ({p}/c.py:4, type-checking) -> {p}.a"
    )


def test_layer_table_parsing():
    text = "# A\n\n## Layers\n\n| Layer | Name | Modules |\n|---|---|---|\n| 0 | core | `errors.py`, `pkg/` |\n"
    text += "| 1 | top | `pkg/__init__.py` |\n\n## Modules\n\n| 7 | x | `y.py` |\n"
    table = layer_table(text)
    assert table == [Layer(0, "core", ("errors.py", "pkg/")), Layer(1, "top", ("pkg/__init__.py",))]
    assert entry_matches("pkg/", f"{PACKAGE}.pkg") and entry_matches("pkg/", f"{PACKAGE}.pkg.a.b")
    assert entry_matches("pkg/__init__.py", f"{PACKAGE}.pkg") and not entry_matches(
        "pkg/__init__.py", f"{PACKAGE}.pkg.a"
    )
    assert not entry_matches("pkg/", f"{PACKAGE}.pkgx") and entry_matches("pkg/a.py", f"{PACKAGE}.pkg.a")
    with pytest.raises(AssertionError, match="pkg: in pkg/, pkg/__init__.py"):
        layers_of([f"{PACKAGE}.pkg"], table)


# --- ptp_drake itself -----------------------------------------------------------------------------------


def test_every_imported_module_exists(imports):
    """An import of a module that is not there (a stale name) would hide from the graph."""
    modules = module_files(ROOT)
    missing = [f"{i.path}:{i.line}: {i.imported}" for i in imports if i.imported not in modules]
    assert not missing, "imports of ptp_drake modules that do not exist:\n" + "\n".join(missing)


def test_layer_table_covers_every_module_once(layers):
    """Every module has exactly one layer (the fixture asserts it) and every entry of the table is a module."""
    modules = module_files(ROOT)
    table = layer_table(ARCHITECTURE.read_text())
    assert [row.number for row in table] == list(range(len(table)))
    stale = [e for row in table for e in row.entries if not any(entry_matches(e, m) for m in modules)]
    assert not stale, f"docs/architecture.md, ## Layers: entries that match no module: {stale}"
    assert set(layers) == set(modules)


def test_module_table_lists_every_module_with_its_layer(layers):
    """The module table of docs/architecture.md: one row per module, none for a module not there, and the
    layer of each row that of the layer table."""
    section = ARCHITECTURE.read_text().split("\n## Modules\n", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([^`]+)` \| (\d+) \|", section, re.MULTILINE)
    files = {str(p.relative_to(ROOT / PACKAGE)): m for m, p in module_files(ROOT).items()}
    listed = [path for path, _ in rows]
    assert len(listed) == len(set(listed)), "a module listed twice"
    assert set(listed) == set(files), (
        f"missing: {sorted(set(files) - set(listed))}; not modules: {sorted(set(listed) - set(files))}"
    )
    wrong = [
        f"{path}: {n}, layer table: {layers[files[path]].number}"
        for path, n in rows
        if int(n) != layers[files[path]].number
    ]
    assert not wrong, "module table rows whose layer is not the layer table's:\n" + "\n".join(wrong)


def test_no_import_cycle(imports):
    graph = import_graph(imports)
    cycles = [f"{cycle_chain(c, graph)}\n  (the cycles join {', '.join(c)})" for c in strongly_connected(graph)]
    assert not cycles, "import cycles (each a chain of imports, file:line of each import):\n" + "\n".join(cycles)


def test_no_import_from_a_lower_layer_to_a_higher_one(imports, layers):
    up = [
        f"{i.path}:{i.line} ({i.kind}): {i.importer} ({_label(layers[i.importer])}) imports "
        f"{i.imported} ({_label(layers[i.imported])})"
        for i in imports
        if layers[i.imported].number > layers[i.importer].number
    ]
    assert not up, "imports against the layering of docs/architecture.md:\n" + "\n".join(up)


def test_a_package_sits_at_or_below_its_modules(layers):
    """Importing ``pkg.sub`` runs ``pkg/__init__.py`` first: a package is no higher than any of its modules."""
    bad = []
    for m, layer in layers.items():
        parent = m.rpartition(".")[0]
        if parent and layers[parent].number > layer.number:
            bad.append(f"{parent} ({_label(layers[parent])}) is the package of {m} ({_label(layer)})")
    assert not bad, "\n".join(bad)


#: Drake's systems, scene graph and multibody: not below layer 3 (pydrake.math and autodiff are formulas).
DRAKE_SYSTEMS = ("pydrake.systems", "pydrake.geometry", "pydrake.multibody")


def _external_imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in a file, lazy ones included."""
    out = []
    for node, _ in _walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name) for a in node.names)
        elif not node.level and node.module:
            out.append((node.lineno, node.module))
    return out


def test_no_drake_system_below_layer_3(layers):
    files = module_files(ROOT)
    bad = [
        f"{files[m].relative_to(ROOT)}:{line}: {m} ({_label(layer)}) imports {name}"
        for m, layer in layers.items()
        if layer.number < 3
        for line, name in _external_imports(files[m])
        if name.startswith(DRAKE_SYSTEMS)
    ]
    assert not bad, "\n".join(bad)


# --- a second process: what importing a module really loads ----------------------------------------------


def _loaded(module: str) -> list[str]:
    """The ptp_drake modules in sys.modules after ``import module`` in a fresh interpreter."""
    code = textwrap.dedent(f"""
        import json, sys
        import {module}
        print(json.dumps(sorted(m for m in sys.modules if m == "{PACKAGE}" or m.startswith("{PACKAGE}."))))
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


def _closure(graph: dict[str, dict[str, Import]], start: str, kinds: set[str]) -> set[str]:
    """Modules reachable from ``start`` over the edges of ``kinds``, with the packages each import runs."""
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        parts = m.split(".")
        for k in range(1, len(parts) + 1):
            if ".".join(parts[:k]) not in seen:
                seen.add(".".join(parts[:k]))
                todo.append(".".join(parts[:k]))
        todo.extend(b for b, imp in graph.get(m, {}).items() if imp.kind in kinds and b not in seen)
    return seen


@pytest.mark.parametrize("module", [f"{PACKAGE}.report", f"{PACKAGE}.campaign.run"])
def test_static_graph_agrees_with_what_an_import_loads(imports, module):
    """module-level closure <= what ``import module`` loads <= closure over every edge (lazy ones included)."""
    graph = import_graph(imports)
    loaded = set(_loaded(module))
    eager = _closure(graph, module, {"module"})
    every = _closure(graph, module, {"module", "function", "type-checking"})
    assert eager <= loaded, f"static module-level imports not loaded: {sorted(eager - loaded)}"
    assert loaded <= every, f"loaded, yet not in the static graph: {sorted(loaded - every)}"
    assert len(eager) > 20


#: One or two modules of each layer below the top: importing one loads no module of a higher layer.
REPRESENTATIVE = [
    "errors",
    "geometry",
    "config",
    "camera",
    "features",
    "sensing.detect",
    "sensor",
    "surfaces",
    "poses",
    "systems",
    "diagrams",
    "simulate",
    "stability",
]


@pytest.mark.parametrize("module", REPRESENTATIVE)
def test_a_lower_module_loads_nothing_above_it(layers, module):
    name = f"{PACKAGE}.{module}"
    above = [f"{m} ({_label(layers[m])})" for m in _loaded(name) if layers[m].number > layers[name].number]
    assert not above, f"import {name} ({_label(layers[name])}) loads " + ", ".join(above)
