"""Dependencies run one way: env <- policies <- marl, solvers <- experiments; inside marl/ the
training core imports no side tool (ensemble, distill) and no hand-written policy."""

import ast

import pytest

from .conftest import ROOT

CORE = ("config", "inputs", "networks", "mixers", "learner", "buffer", "trainer", "rollout")
SIDE = ("marl.ensemble", "marl.distill", "policies", "experiments")
# Each file and the packages (or modules) it must not import.
FORBIDDEN = {f"marl/{name}.py": SIDE for name in [*CORE, "policy"]}
for package, above in (
    ("env", ("policies", "marl", "solvers", "experiments")),
    ("policies", ("marl", "solvers", "experiments")),
    ("solvers", ("marl", "experiments")),
):
    FORBIDDEN.update({f"{package}/{p.name}": above for p in (ROOT / package).glob("*.py")})


def imported(path) -> set[str]:
    """Every module `path` imports, at the top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse((ROOT / path).read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(FORBIDDEN))
def test_a_module_imports_nothing_of_the_layers_above_it(path):
    above = FORBIDDEN[path]
    wrong = sorted(m for m in imported(path) if m.split(".")[0] in above or m.startswith(above))
    assert wrong == [], f"{path} imports {wrong}"
