"""The house as built: the package's imports, read with ``ast``, point one way.

Layers, lowest first (a module may import its own layer and the ones below):

    base         timesim (the lazy face), timesim.version, timesim.constants, timesim.jit,
                 timesim.resources
    config       TOML -> validated, frozen parameter dataclasses
    files        HDF5 result, run and sweep files; JSON values
    model        grid, families, kernels, activity, noise spectra: one model definition
    solvers      state space, eigen, poles, frequency domain, quadrature, self-tuning,
                 stability thresholds
    timedomain   stepper, inputs, adaptation, the checkpointed run
    validation   the time domain against the spectral solvers
    commands     the service layer: config -> result object, sweeps
    experiments  the experiments, by topic
    paper        the paper's figures: registry, build service, drawing, headline values
    cli          argument parsing and printing; nothing imports it

Every import counts, also one inside a function. The test also refuses an import
cycle between modules and a private name (``_x``) imported from another module.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "timesim"
LAYERS = ("base", "config", "files", "model", "solvers", "timedomain", "validation",
          "commands", "experiments", "paper", "cli")
BASE = {"timesim", "timesim.version", "timesim.constants", "timesim.jit", "timesim.resources"}


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer_of(module: str) -> str:
    if module in BASE:
        return "base"
    sub = module.split(".")[1]
    if sub not in LAYERS:
        raise AssertionError(f"{module}: in no layer; add its package to LAYERS in "
                             "tests/test_layers.py (and to the layer list of docs)")
    return sub


def imports(path: Path, module: str, is_package: bool):
    """(imported module, names taken from it, line) for every import in ``path`` of a
    module of the package."""
    tree = ast.parse(path.read_text(), str(path))
    here = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "timesim" or a.name.startswith("timesim."):
                    yield a.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target != "timesim" and not target.startswith("timesim."):
                continue
            names = [a.name for a in node.names]
            yield target, names, node.lineno
            for name in names:          # ``from pkg import module`` imports the module
                yield f"{target}.{name}", [], node.lineno


def graph(package: Path = PACKAGE, root: Path = ROOT):
    """{module: [(imported module, names, line)]} of every module under ``package``,
    imports of names that are not modules resolved to the module that defines them."""
    files = {module_name(p, root): p for p in package.rglob("*.py")}
    edges = {}
    for mod, path in files.items():
        out = []
        for target, names, line in imports(path, mod, path.name == "__init__.py"):
            if target in files:
                out.append((target, names, line))
        edges[mod] = out
    return files, edges


def violations(package: Path = PACKAGE, root: Path = ROOT) -> list[str]:
    files, edges = graph(package, root)
    found = []
    for mod, out in edges.items():
        rank = LAYERS.index(layer_of(mod))
        for target, names, line in out:
            where = f"{files[mod].relative_to(root)}:{line}"
            if LAYERS.index(layer_of(target)) > rank:
                found.append(f"{where}: {mod} ({layer_of(mod)}) imports {target} "
                             f"({layer_of(target)}), a higher layer")
            for name in names:
                if name.startswith("_") and not name.startswith("__") and target != mod:
                    found.append(f"{where}: {mod} imports the private name {name} "
                                 f"from {target}")
    found += [f"import cycle: {' -> '.join(c)}" for c in cycles(edges)]
    return found


def cycles(edges) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (or a module
    importing itself), found by Tarjan's algorithm."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w, _, _ in edges.get(v, ()):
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
            if len(comp) > 1 or any(w == v for w, _, _ in edges.get(v, ())):
                out.append(sorted(comp) + [sorted(comp)[0]])

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_package_keeps_its_layers():
    found = violations()
    assert not found, "\n".join(found)


def test_nothing_imports_the_cli():
    _, edges = graph()
    users = [m for m, out in edges.items() if not m.startswith("timesim.cli")
             and any(t.startswith("timesim.cli") for t, _, _ in out)]
    assert not users, users


@pytest.mark.parametrize("planted, expected", [
    ("from timesim.cli.main import main\n", "a higher layer"),
    ("from timesim.solvers.eigen import ShiftInvert as _S\n"
     "from timesim.model.kernels import _hidden\n", "private name _hidden"),
    ("import timesim.model.extra\n", "import cycle"),
])
def test_a_planted_violation_is_found(tmp_path, planted, expected):
    """A copy of the package with one bad import added fails the check, naming it."""
    import shutil

    copy = tmp_path / "timesim"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    target = copy / "model" / "extra.py"
    target.write_text('"""A planted module."""\n' + planted)
    if expected == "import cycle":
        grid = copy / "model" / "grid.py"
        grid.write_text(grid.read_text() + "\nimport timesim.model.extra  # noqa\n")
        target.write_text('"""A planted module."""\nimport timesim.model.grid\n')
    found = violations(copy, tmp_path)
    assert any(expected in f for f in found), found
