"""Shared test fixtures.

The FMU wrapper classes are importable in-process (no build) because their
folders are put on ``sys.path`` here, exactly as the FMU's ``resources/``
folder is on the host's path at run time.  ``built_fmus`` builds every FMU of
the checkout once per test session into a temporary folder.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (reproducible CI); run with
# HYPOTHESIS_PROFILE=explore to draw fresh ones.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

ROOT = Path(__file__).resolve().parent.parent
for sub in ("fmus", "fmus/plant", "fmus/controller", "fmus/allocator", "fmus/scenario"):
    p = str(ROOT / sub)
    if p not in sys.path:
        sys.path.insert(0, p)


@pytest.fixture(scope="session", autouse=True)
def _temporary_folders_of_the_suites_own(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Every temporary folder made while the suite runs - by a test, an FMU, fmpy, Dask or a process
    any of them starts - goes under this session's pytest folder (``TMPDIR`` and ``tempfile``'s
    default), not into the system's: a folder a failed run leaves behind is pytest's to clean up."""
    import tempfile

    base = tmp_path_factory.mktemp("tmp")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TMPDIR", str(base))
        mp.setattr(tempfile, "tempdir", str(base))
        yield base


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Build every FMU of this checkout once; map FMU name -> .fmu path."""
    from fmus.build import build_all

    out = tmp_path_factory.mktemp("fmus")
    return {p.stem: p for p in build_all(out, quiet=True)}


@pytest.fixture(scope="session")
def ssp_archives(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The SSP variants packed once with this session's FMUs; variant -> ``.ssp`` (unpacked copies beside)."""
    from orchestration.variants import pack

    out = tmp_path_factory.mktemp("ssp")
    return {p.stem: p for p in pack(next(iter(built_fmus.values())).parent, out)}


@pytest.fixture(scope="session")
def twins(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The native twins of this session's FMUs, built once; map FMU name -> .fmu path."""
    import shutil

    from fmus.build_native import build_twins

    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler: the build skips the native twins")
    out = tmp_path_factory.mktemp("native")
    return {p.stem: p for p in build_twins(next(iter(built_fmus.values())).parent, out, quiet=True)}


@pytest.fixture(scope="session")
def native_archives(twins: dict[str, Path], ssp_archives: dict[str, Path]) -> dict[str, Path]:
    """The SSP variants packed with the twins, beside the Python ones; variant -> ``<variant>_native.ssp``."""
    from orchestration.variants import NATIVE_SUFFIX, pack

    out = next(iter(ssp_archives.values())).parent
    return {p.stem[:-len(NATIVE_SUFFIX)]: p for p in pack(next(iter(twins.values())).parent, out,
                                                          suffix=NATIVE_SUFFIX)}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that needs this checkout's FMUs (``built_fmus``, directly or through another fixture) is
    marked ``fmu`` by that alone, so ``-m "not fmu"`` leaves out every test that builds them."""
    for item in items:
        if "built_fmus" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.fmu)
