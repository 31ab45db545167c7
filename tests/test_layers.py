"""The layout's rule, read from the source: imports run one way down the layers, no circles.

Every import counts, including the ones deferred into functions (a deferred import hides a
circle from Python, not from a reader).
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Where each installed package's files live (setuptools package-dir in pyproject.toml).
SOURCES = {
    "insbench": ROOT / "insbench",
    "insbench.baselines": ROOT / "baselines",
    "insbench.suites": ROOT / "suites",
}
# Bottom first; a module may import its own layer (without a circle) and the ones below.
# "insbench" is the facade (``import insbench as ib``): it re-exports the layers under it. The
# filter engine sits under it: it imports the layers it needs, never the facade.
LAYERS = {
    "insbench.validation": 0,
    "insbench.suites": 0,
    "insbench.nav": 1,
    "insbench.sim": 2,
    "insbench.data": 3,
    "insbench.protocol": 4,
    "insbench.filters": 5,
    "insbench": 6,
    "insbench.learned": 7,
    "insbench.baselines": 7,
    "insbench.store": 8,
    "insbench.outputs": 9,
    "insbench.harness": 10,
    "insbench.selfcheck": 10,
    "insbench.cli": 11,
    "insbench.__main__": 12,
}


def modules():
    """{module name: path} of every source file of the installed packages."""
    out = {}
    for package, folder in SOURCES.items():
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join((package, *parts))] = path
    return out


def imports(name, path, known):
    """The insbench modules that module `name` imports anywhere in its file."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")
            base = base[: len(base) - node.level + 1] if node.level else []
            source = ".".join(base + ([node.module] if node.module else []))
            # `from pkg import sub` imports the submodule when there is one.
            targets = [
                f"{source}.{a.name}" if f"{source}.{a.name}" in known else source
                for a in node.names
            ]
        else:
            continue
        found |= {t for t in targets if t == "insbench" or t.startswith("insbench.")}
    return found


def layer(name):
    """Rank of a module: its longest prefix in LAYERS."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        prefix = ".".join(parts[:k])
        if prefix in LAYERS:
            return LAYERS[prefix]
    raise KeyError(name)


def violations(graph):
    """Imports that run up the layers, and the circles, of {module: imported modules}."""
    upward = sorted((a, b) for a, bs in graph.items() for b in bs if layer(b) > layer(a))
    circles, state = [], {}

    def visit(node, trail):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                circles.append(trail[trail.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, trail + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return upward, circles


@pytest.fixture(scope="module")
def graph():
    known = modules()
    return {name: imports(name, path, known) - {name} for name, path in known.items()}


@pytest.mark.slow
def test_every_module_has_a_layer(graph):
    unplaced = []
    for name in graph:
        try:
            layer(name)
        except KeyError:
            unplaced.append(name)
    assert not unplaced, f"place these modules in LAYERS: {unplaced}"


def test_imports_run_down_the_layers_without_circles(graph):
    upward, circles = violations(graph)
    assert not upward, f"imports up the layers: {upward}"
    assert not circles, f"import circles: {circles}"


def test_the_graph_is_read_from_the_source(graph):
    # Spot checks that the parser resolves relative, deferred and package imports.
    assert "insbench.protocol.api" in graph["insbench.protocol.scenario"]
    assert "insbench.harness.runner" in graph["insbench.cli"]  # deferred into a function
    assert "insbench.nav" in graph["insbench.filters.ekf"]
    assert "insbench.filters.ekf" in graph["insbench.baselines.ekf"]
    assert "insbench.filters.constraint" in graph["insbench.learned.nhc_covariance"]
    assert "insbench" in graph["insbench.baselines.oracle"]


def test_the_checker_catches_an_upward_import_and_a_circle():
    upward, _ = violations({"insbench.nav.earth": {"insbench.harness.runner"}})
    assert upward == [("insbench.nav.earth", "insbench.harness.runner")]
    _, circles = violations(
        {"insbench.sim.a": {"insbench.sim.b"}, "insbench.sim.b": {"insbench.sim.a"}}
    )
    assert circles == [["insbench.sim.a", "insbench.sim.b", "insbench.sim.a"]]
