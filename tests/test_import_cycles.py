"""No import cycle among the modules of jspartan, sims, training, mpc and common.

Every module is parsed with ``ast`` (nothing is imported). An edge A -> B is any import of B
in A: at the top level, inside a function or class, and through a module ``__getattr__``
(an ``importlib.import_module("...")`` call, or a module name spelled as a string inside it).
``from P import n`` is an edge to the module ``P.n`` where that is a module, else to ``P``.
Imports under ``if TYPE_CHECKING:`` do not run and are not edges. Any cycle fails the test,
printed module by module.

This is stricter than the ``acyclic_siblings`` contract of lint-imports (modules of one
package, top-level imports only): ``sims.scene -> sims.saras_layout -> sims.saras_scene ->
sims._render_scene -> sims.scene``, closed through a ``sims.saras_layout.__getattr__`` (since
removed), passed that contract and failed this test.
"""

import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("jspartan", "sims", "training", "mpc", "common")


def _modules() -> dict[str, str]:
    """Module name -> file path, for every module of PACKAGES."""
    mods = {}
    for pkg in PACKAGES:
        for d, dirs, files in os.walk(os.path.join(ROOT, pkg)):
            dirs[:] = sorted(x for x in dirs if x != "__pycache__")
            for f in sorted(files):
                if not f.endswith(".py"):
                    continue
                rel = os.path.relpath(os.path.join(d, f), ROOT)[: -len(".py")]
                parts = rel.split(os.sep)
                if parts[-1] == "__init__":
                    parts = parts[:-1]
                mods[".".join(parts)] = os.path.join(d, f)
    return mods


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _nodes(tree: ast.AST):
    """Every node of the tree but those under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                stack.extend(child.orelse)
            else:
                stack.append(child)


def _target(name: str, mods) -> str | None:
    """The module of ours that ``import name`` loads (name itself or its nearest parent)."""
    while name:
        if name in mods:
            return name
        name = name.rpartition(".")[0]
    return None


def _edges(name: str, path: str, mods) -> set[str]:
    with open(path) as f:
        tree = ast.parse(f.read(), path)
    is_pkg = os.path.basename(path) == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out = set()
    for node in _nodes(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out.add(_target(a.name, mods))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                up = up[: len(up) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.add(sub if sub in mods else _target(base, mods))
        elif isinstance(node, ast.Call):
            f = node.func
            called = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if called in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    out.add(_target(arg.value, mods))
        elif isinstance(node, ast.FunctionDef) and node.name == "__getattr__":
            for sub in ast.walk(node):
                if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
                    if sub.value in mods:
                        out.add(sub.value)
    out.discard(None)
    out.discard(name)
    return out


def _graph():
    mods = _modules()
    return {m: _edges(m, p, mods) for m, p in mods.items()}


def _cycles(graph) -> list[list[str]]:
    """One cycle through each strongly connected component of more than one module."""
    index, low, on, stack, comps = {}, {}, set(), [], []
    counter = [0]

    def visit(v):  # Tarjan, iteratively (no recursion limit)
        work = [(v, iter(sorted(graph[v])))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        while work:
            node, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[node] = min(low[node], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    if len(comp) > 1:
                        comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for comp in comps:
        inside = set(comp)
        start = comp[0]
        # Shortest path from start back to start inside the component (breadth first).
        prev, frontier, found = {start: None}, [start], None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v] & inside):
                    if w == start:
                        found = v
                        break
                    if w not in prev:
                        prev[w] = v
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        path, v = [], found
        while v is not None:
            path.append(v)
            v = prev[v]
        cycles.append(path[::-1] + [start])
    return cycles


def test_the_graph_sees_imports_of_every_kind(tmp_path):
    src = tmp_path / "m.py"
    src.write_text(
        "import importlib\n"
        "from typing import TYPE_CHECKING\n"
        "from p import q\n"
        "from p.q import name\n"
        "if TYPE_CHECKING:\n"
        "    import p.hidden\n"
        "def f():\n"
        "    from . import inner\n"
        "def __getattr__(n):\n"
        "    return getattr(importlib.import_module('p.lazy'), n) if n else 'p.named'\n"
    )
    mods = {m: "" for m in ("p", "p.m", "p.q", "p.inner", "p.lazy", "p.named", "p.hidden")}
    assert _edges("p.m", str(src), mods) == {"p.q", "p.inner", "p.lazy", "p.named"}
    assert "jspartan.config" in _graph()["training.results_cli"]  # inside a function
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    cycles = _cycles(_graph())
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)
