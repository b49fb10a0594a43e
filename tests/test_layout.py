"""DESIGN.md's layout, checked on the source: nothing imports upward, no circle of imports between files,
ident's estimator families import the core and no sibling family, and no module grows past about 800 lines.

(Issue 17: ident/ had a circle static <-> summary <-> static_variants, synthetic/ arm <-> simulator <->
subjects <-> linear, and protocols/formats c3d <-> kinarm.)
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocols", "synthetic", "ident", "reports")
#: What each top-level package may import of the others (DESIGN.md: protocols nothing; synthetic protocols;
#: ident protocols and synthetic's mechanics; reports everything).
ALLOWED = {"protocols": set(), "synthetic": {"protocols"}, "ident": {"protocols", "synthetic"},
           "reports": {"protocols", "synthetic", "ident"}}
#: synthetic's modules that ident may use: the mechanics, not the subjects or the simulator.
MECHANICS = {"synthetic.chain", "synthetic.joint_space", "synthetic.muscles", "synthetic.batch", "synthetic"}
FAMILIES = ("static", "timedomain", "frequency", "design")
MAX_LINES = 800


def _modules():
    for top in PACKAGES:
        for path in (ROOT / top).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            yield name, path, parts[-1] == "__init__"


def _imports(name: str, path: Path, is_pkg: bool) -> set[str]:
    """The project modules `path` imports (at the top or inside functions), resolved to dotted names."""
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = base[: len(base) - node.level + 1]
                mod = ".".join(pkg + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            cands = [mod] + [f"{mod}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            cands = [a.name for a in node.names]
        else:
            continue
        for c in cands:
            if c.split(".")[0] in PACKAGES:
                out.add(c)
    return out


def _graph():
    mods = {name: (path, is_pkg) for name, path, is_pkg in _modules()}
    graph = {}
    for name, (path, is_pkg) in mods.items():
        targets = set()
        for imp in _imports(name, path, is_pkg):
            while imp and imp not in mods:  # a name imported from a module: the module
                imp = imp.rpartition(".")[0]
            if imp and imp != name:
                targets.add(imp)
        graph[name] = targets
    return graph


def test_nothing_imports_upward():
    bad = [(a, b) for a, bs in _graph().items() for b in bs
           if b.split(".")[0] != a.split(".")[0] and b.split(".")[0] not in ALLOWED[a.split(".")[0]]]
    assert not bad, bad
    ident_synthetic = [(a, b) for a, bs in _graph().items() if a.startswith("ident") for b in bs
                       if b.startswith("synthetic") and b not in MECHANICS]
    assert not ident_synthetic, ident_synthetic


def test_no_circle_of_imports_between_files():
    """Package __init__ files re-export their modules, so edges into an __init__ from its own package's
    modules are the only ones left out."""
    graph = _graph()
    pkgs = {n for n, (_, is_pkg) in {name: (p, i) for name, p, i in _modules()}.items() if is_pkg}
    edges = {a: {b for b in bs if not (b in pkgs and a.startswith(b + "."))} for a, bs in graph.items()}
    edges = {a: {b for b in bs if b not in pkgs} for a, bs in edges.items()}
    # Tarjan's strongly connected components
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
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

    for v in list(edges):
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_ident_families_import_the_core_and_no_sibling():
    bad = []
    for a, bs in _graph().items():
        if not a.startswith("ident.") or a == "ident":  # ident/__init__ re-exports the families
            continue
        fam = a.split(".")[1] if a.split(".")[1] in FAMILIES else None
        for b in bs:
            if b.startswith("ident.") and b.split(".")[1] in FAMILIES and b.split(".")[1] != fam:
                bad.append((a, b))
    assert not bad, bad


def test_no_module_grows_past_about_800_lines():
    long = [(str(p.relative_to(ROOT)), n) for _, p, _ in _modules()
            if (n := len(p.read_text().splitlines())) > MAX_LINES]
    assert not long, long
