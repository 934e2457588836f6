"""The import graph of the project (ast, no import executed) against docs/architecture.md:
no import cycle, no import that runs up the layers the document lists, no private name
(``_x``) imported from another module, no library module importing the CLI."""

import ast
import re
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("plant", "controllers", "fmus", "cosim")
DOC = ROOT / "docs" / "architecture.md"


def _modules():
    """module name -> path, for every .py of the project's packages and build_fmus.py."""
    mods = {"build_fmus": ROOT / "build_fmus.py"}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            parts = p.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = p
    return mods


MODULES = _modules()


def _resolve(name):
    """The project module a dotted name refers to (a module, or a name inside one)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(mod, path):
    """[(target module, imported names or None, line)] of one file."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                t = _resolve(a.name)
                if t:
                    out.append((t, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                full = ".".join(base + ([node.module] if node.module else []))
            else:
                full = node.module or ""
            for a in node.names:
                sub = f"{full}.{a.name}"
                if sub in MODULES:              # from package import module
                    out.append((sub, None, node.lineno))
                else:
                    t = _resolve(full)
                    if t:
                        out.append((t, a.name, node.lineno))
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def layers():
    """The layer table of docs/architecture.md: [(layer number, [module prefixes])], lowest
    first.  Rows look like ``| 3 | `cosim.log` | ... |``."""
    rows = []
    for line in DOC.read_text().splitlines():
        m = re.match(r"^\|\s*(\d+)\s*\|([^|]*)\|", line)
        if m:
            rows.append((int(m.group(1)), re.findall(r"`([\w.]+)`", m.group(2))))
    return sorted(rows)


def layer_of(mod, table):
    best = None
    for n, prefixes in table:
        for p in prefixes:
            if mod == p or mod.startswith(p + "."):
                if best is None or len(p) > best[1]:
                    best = (n, len(p))
    return None if best is None else best[0]


def test_every_module_has_a_layer():
    table = layers()
    assert table, "docs/architecture.md has no layer table"
    missing = [m for m in MODULES if layer_of(m, table) is None]
    assert not missing, missing


def test_no_import_runs_up_the_layers():
    table = layers()
    bad = []
    for m, imps in GRAPH.items():
        for t, _name, line in imps:
            if t != m and layer_of(t, table) > layer_of(m, table):
                bad.append(f"{MODULES[m].relative_to(ROOT)}:{line}: {m} (layer "
                           f"{layer_of(m, table)}) imports {t} (layer {layer_of(t, table)})")
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    succ = defaultdict(set)
    for m, imps in GRAPH.items():
        for t, _n, _l in imps:
            # a package's __init__ importing its own modules is how it exports them
            if t != m and not t.startswith(m + "."):
                succ[m].add(t)
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):                         # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in succ[v]:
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
    for v in list(MODULES):
        if v not in index:
            visit(v)
    assert not cycles, "\n".join(" <-> ".join(c) for c in cycles)


def test_no_private_name_crosses_a_module():
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line}: {name} from {t}"
           for m, imps in GRAPH.items() for t, name, line in imps
           if name and name.startswith("_") and not name.startswith("__") and t != m]
    assert not bad, "\n".join(bad)


def test_no_library_module_imports_the_cli():
    bad = [m for m, imps in GRAPH.items() for t, _n, _l in imps
           if t == "cosim.cli" and m != "cosim.cli"]
    assert not bad, bad
