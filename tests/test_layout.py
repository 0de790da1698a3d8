"""The house rules of the package layout (README "Where things are"), checked on the source:

* subpackages in pipeline order, each importing only from itself and earlier stages;
* no import cycle between modules;
* a module never imports its own subpackage's ``__init__`` (siblings directly: no hidden cycle);
* imports inside functions only of the lazy-by-design heavy modules, each with a comment;
* every module has a docstring, and one over 500 lines says why in it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "fnlp_bench"
#: pipeline order; a module may import from its own stage and earlier ones
STAGES = ("errors", "core", "nlp", "solve", "conflicts", "data", "learn", "plan", "bench", "cli")
#: third-party modules that may be imported inside a function (start-up time, optional extras, or
#: only needed in worker processes)
LAZY = {"torch", "pybullet", "pybullet_data", "pybullet_utils", "dask", "distributed", "matplotlib", "optuna",
        "h5py", "PIL", "threadpoolctl", "ctypes", "torch_geometric", "multiprocessing", "duckdb", "pandas",
        "datasets", "tqdm", "sqlalchemy"}
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(ROOT.rglob("*.py")):
        rel = p.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _stage(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2:
        return None  # the top-level package
    return STAGES.index(parts[1]) if parts[1] in STAGES else None


def _imports(path: Path) -> list[tuple[str, bool, ast.stmt]]:
    """(imported module, inside a function?, node) for every import of ``path``."""
    tree = ast.parse(path.read_text())
    out = []

    def visit(node, in_func):
        for child in ast.iter_child_nodes(node):
            f = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                out.extend((a.name, in_func, child) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                if child.module == "fnlp_bench" or child.module.startswith("fnlp_bench."):
                    # `from fnlp_bench.core import geometry` imports the submodule
                    for a in child.names:
                        sub = f"{child.module}.{a.name}"
                        out.append((sub if sub in MODULES else child.module, in_func, child))
                else:
                    out.append((child.module, in_func, child))
            elif isinstance(child, ast.ImportFrom):
                raise AssertionError(f"{path}: relative import (use absolute fnlp_bench.* imports)")
            visit(child, f)

    visit(tree, False)
    return out


def _internal(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_pipeline_order(module):
    mine = _stage(module)
    if mine is None:
        return
    for name, _, _ in _imports(MODULES[module]):
        target = _internal(name) if name.startswith("fnlp_bench") else None
        if target is None:
            continue
        theirs = _stage(target)
        assert theirs is None or theirs <= mine, f"{module} imports {target}, a later stage"
        if theirs == mine and target == ".".join(module.split(".")[:2]) and module != target \
                and not module.endswith("__main__"):
            raise AssertionError(f"{module} imports its own subpackage {target}: import the sibling module")


def test_no_import_cycle():
    graph = {m: sorted({t for n, f, _ in _imports(p) if not f and n.startswith("fnlp_bench")
                        for t in [_internal(n)] if t and t != m}) for m, p in MODULES.items()}
    state: dict[str, int] = {}

    def dfs(m, stack):
        state[m] = 1
        for t in graph.get(m, []):
            if t == "fnlp_bench":
                continue
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                dfs(t, stack + [t])
        state[m] = 2

    for m in graph:
        if m not in state:
            dfs(m, [m])


@pytest.mark.parametrize("module", sorted(MODULES))
def test_function_level_imports_are_lazy_by_design(module):
    path = MODULES[module]
    lines = path.read_text().splitlines()
    for name, in_func, node in _imports(path):
        if not in_func:
            continue
        top = name.split(".")[0]
        here = lines[node.lineno - 1]
        k = node.lineno - 2  # the comment block right above the import
        block = []
        while k >= 0 and lines[k].strip().startswith("#"):
            block.append(lines[k].strip())
            k -= 1
        above = " ".join(block)
        said = "#" in here or above.startswith("#")
        if top == "fnlp_bench":
            # the CLI defers its own stages (start-up time of commands that do not need them);
            # elsewhere an internal import is deferred only with a stated reason ("# lazy: ...")
            assert module.startswith("fnlp_bench.cli") or "lazy" in here + above, \
                f"{module}:{node.lineno}: function-level import of {name} without a '# lazy: why' comment"
        else:
            assert top in LAZY, f"{module}:{node.lineno}: function-level import of {name} (not lazy by design)"
            assert said or module.startswith("fnlp_bench.cli"), f"{module}:{node.lineno}: a lazy import says why in a comment"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_have_a_docstring_and_a_size_reason(module):
    path = MODULES[module]
    text = path.read_text()
    doc = ast.get_docstring(ast.parse(text))
    assert doc, f"{module} has no docstring"
    n = len(text.splitlines())
    if n > MAX_LINES:
        assert "lines" in doc, f"{module} has {n} lines; say why in its docstring (or split it)"


def test_stage_order_matches_the_subpackages():
    found = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert found == set(STAGES) - {"errors"}
