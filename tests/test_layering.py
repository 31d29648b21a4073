"""The layers point one way: the core imports no wrapper, host or master; the FMUs import no master.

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
