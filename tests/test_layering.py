"""The layers point one way: the core imports no wrapper, host or master; the FMUs import no master;
no module imports itself round a circle.

Read from the source (every ``import`` statement, those inside functions included), and, for
what the source cannot show (``importlib``, subprocesses), the FMU build is run in a process
where importing ``orchestration`` fails.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("microraptor", "fmus", "orchestration")


def _imports(package: str) -> dict[str, set[str]]:
    """Module file (relative) -> the top-level packages it imports."""
    out: dict[str, set[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        names: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        out[str(path.relative_to(ROOT))] = names
    return out


def _module_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (a name imported from a package counts as its
    submodule when it is one, else as the package)."""
    files = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph: dict[str, set[str]] = {}
    for module, path in files.items():
        here = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = here[:len(here) - node.level + 1] if node.level else []
                target = ".".join([*base, *([node.module] if node.module else [])])
                subs = {f"{target}.{a.name}" for a in node.names} & files.keys()
                deps.update(subs)
                if len(subs) < len(node.names):
                    deps.add(target)
        graph[module] = {d for d in deps if d in files and d != module}
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles() -> None:
    graph = _module_graph()
    assert len(graph) > 50 and "orchestration.campaign" in graph["orchestration.cli"]  # the graph is read
    assert _circles(graph) == []
    assert _circles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]  # and a circle would be found


@pytest.mark.parametrize(("package", "forbidden"), [
    ("microraptor", {"fmus", "orchestration", "pythonfmu", "fmpy"}),
    ("fmus", {"orchestration"}),
])
def test_a_layer_imports_nothing_above_it(package: str, forbidden: set[str]) -> None:
    wrong = {f: sorted(names & forbidden) for f, names in _imports(package).items() if names & forbidden}
    assert wrong == {}


def test_the_fmu_build_runs_where_orchestration_cannot_be_imported(tmp_path: Path) -> None:
    blocker = tmp_path / "blocker"
    blocker.mkdir()
    (blocker / "orchestration.py").write_text("raise ImportError('the FMU build must not import orchestration')\n")
    code = (f"import sys; sys.path.insert(0, {str(blocker)!r}); sys.path.insert(1, {str(ROOT)!r}); "
            "from fmus.build import main; sys.exit(main(['Scenario', '--out', sys.argv[1]]))")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "fmus")], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "fmus" / "Scenario.fmu").is_file()


def test_no_source_file_is_longer_than_a_concept() -> None:
    """A module a concept (libcosim, Reference-FMUs): at most 600 lines a source file."""
    lengths = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines())
               for package in PACKAGES for p in (ROOT / package).rglob("*.py")}
    assert len(lengths) > 50  # the tree is read
    assert {f: n for f, n in lengths.items() if n > 600} == {}
