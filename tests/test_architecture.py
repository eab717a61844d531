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
ENTRY_POINTS = {"__main__.py"}  # `python -m gem` runs the gemlab command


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
            if f.name in ENTRY_POINTS:
                continue
            for mod in _imports(f):
                if mod in ALLOWED and mod not in allowed:
                    bad.append(f"{f.relative_to(SRC)} imports {mod}")
    assert not bad, bad


def test_rule_checker_sees_a_violation(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("from gem.solver import GEMSolver\nimport granular.scene\n")
    assert list(_imports(f)) == ["gem", "granular"]
