"""The layers of the house, as the imports of every module show them (function-local imports
included), and the size of its modules and functions."""

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cosim", "plant", "ecus", "faults", "diagnosis", "scenarios", "studies")
#: What each layer may import of ours; "diagnosis" is the offline methods, "online" the
#: monitoring on the bus (diagnosis/online), which shares the residual test's statistic.
ALLOWED = {
    "cosim": {"cosim"},
    "plant": {"cosim", "plant"},
    "ecus": {"cosim", "ecus"},
    "faults": {"cosim", "faults"},
    "diagnosis": {"cosim", "diagnosis", "diagnosis.residuals"},
    "online": {"cosim", "online", "diagnosis.residuals"},
    "scenarios": {"cosim", "plant", "ecus", "faults", "online", "diagnosis.residuals", "scenarios"},
    "studies": {*PACKAGES, "online", "diagnosis.residuals"},
}
MODULE_LINES = 350
FUNCTION_LINES = 60


def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            found[name.removesuffix(".__init__")] = path
    return found


def _type_checking(node: ast.If) -> bool:
    return isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"


def imports(path: Path) -> set[str]:
    """Every module a file imports, wherever in it (but not under TYPE_CHECKING)."""
    tree = ast.parse(path.read_text())
    skipped = {
        id(n)
        for b in ast.walk(tree)
        if isinstance(b, ast.If) and _type_checking(b)
        for n in ast.walk(b)
        if n is not b
    }
    out = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def layer(module: str) -> str:
    if module.startswith("diagnosis.online"):
        return "online"
    return module.split(".")[0]


def ours(name: str) -> str | None:
    """The layer (or the one shared module) an imported name belongs to, if ours."""
    if name == "diagnosis.residuals" or name.startswith("diagnosis.residuals."):
        return "diagnosis.residuals"
    top = name.split(".")[0]
    if top not in PACKAGES:
        return None
    return layer(name)


GRAPH = {m: imports(p) for m, p in modules().items()}


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_go_one_way(module):
    allowed = ALLOWED[layer(module)]
    wrong = sorted({n for n in GRAPH[module] if (o := ours(n)) and o not in allowed})
    assert not wrong, f"{module} imports {wrong}"


def test_only_the_plant_imports_fmpy():
    users = {m for m, names in GRAPH.items() if any(n.split(".")[0] == "fmpy" for n in names)}
    assert users and {layer(m) for m in users} == {"plant"}


def test_only_the_studies_import_both_the_scenarios_and_the_methods():
    def offline(n: str) -> bool:
        return ours(n) == "diagnosis"

    both = {
        m
        for m, names in GRAPH.items()
        if any(ours(n) == "scenarios" for n in names) and any(offline(n) for n in names)
    }
    assert both and {layer(m) for m in both} == {"studies"}


def test_no_import_cycles():
    known = set(GRAPH)
    edges = defaultdict(set)
    for m, names in GRAPH.items():
        for n in names:
            target = n if n in known else n.rpartition(".")[0]
            if target in known and target != m:
                edges[m].add(target)
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in edges[m]:
            assert state.get(n) != 1, f"import cycle: {' -> '.join([*path, m, n])}"
            if n not in state:
                visit(n, [*path, m])
        state[m] = 2

    for m in sorted(known):
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_modules_and_functions_stay_small(module):
    path = modules()[module]
    text = path.read_text()
    assert text.count("\n") <= MODULE_LINES, f"{path}: {text.count(chr(10))} lines"
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            assert n <= FUNCTION_LINES, f"{path}:{node.lineno} {node.name}: {n} lines"
