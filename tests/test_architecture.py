"""The import rule of ARCHITECTURE.md: shared code imports no solver; solvers do not import
each other; comparisons read records, never solver internals."""
import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
ALLOWED = {
    "granular": {"granular"},
    "gem": {"granular", "gem"},
    "dem_reference": {"granular", "dem_reference"},
    "comparisons": {"granular", "comparisons"},
    "gemlab": {"granular", "gem", "dem_reference", "comparisons", "gemlab"},
}
ENTRY_POINTS = {"gem/__main__.py"}  # `python -m gem` runs the gemlab command: that file only


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


def test_import_rule():
    bad = []
    for pkg, allowed in ALLOWED.items():
        files = sorted((SRC / pkg).rglob("*.py"))
        assert files, pkg
        for f in files:
            if f.relative_to(SRC).as_posix() in ENTRY_POINTS:
                continue
            for mod in _imports(f):
                if mod in ALLOWED and mod not in allowed:
                    bad.append(f"{f.relative_to(SRC)} imports {mod}")
    assert not bad, bad


def test_rule_checker_sees_a_violation(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("from gem.solver import GEMSolver\nimport granular.scene\n")
    assert list(_imports(f)) == ["gem", "granular"]


def test_the_solver_registry_names_solver_packages_only():
    """granular.solvers names each solver by import path (loaded when used): those paths lie
    in the solver packages, never in gemlab or comparisons."""
    from granular.solvers import SOLVERS
    for k in SOLVERS.values():
        for ref in (k.solver, k.stats, k.settings):
            if ref is not None:
                assert ref.split(".")[0] in {"gem", "dem_reference"}, (k.name, ref)


def _module_graph():
    """module -> the project modules it imports (function-local imports included; those
    under `if TYPE_CHECKING:` are type names, not imports)."""
    def name(f):
        parts = list(f.relative_to(SRC).with_suffix("").parts)
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
    mods = {name(f): f for pkg in ALLOWED for f in (SRC / pkg).rglob("*.py")}

    def resolve(n):
        while n and n not in mods:
            n = n.rpartition(".")[0]
        return n
    graph = {}
    for m, f in mods.items():
        tree = ast.parse(f.read_text())
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                       and getattr(node.test, "id", None) == "TYPE_CHECKING"
                       for n in ast.walk(node)}
        deps = set()
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            names = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for n in names:
                r = resolve(n) if n.split(".")[0] in ALLOWED else ""
                if r and r != m and not m.startswith(r + "."):
                    deps.add(r)
        graph[m] = deps
    return graph


def _circles(graph):
    """The strongly connected sets of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    """No module reaches itself through imports, function-local ones included: gemlab's two
    circles (compare and compare_report, paper and report) and granular's (the state read
    a run file through the record's check, the record measures the state; the check is
    granular.runfile.require_record now) are open, and no new one may appear."""
    found = _circles(_module_graph())
    assert not found, found


def test_the_circle_finder_sees_a_circle():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
