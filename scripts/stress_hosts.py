"""Run the FMUs in many fresh processes under every host we support, beside other project processes.

    python scripts/stress_hosts.py                       # 200 processes, the hosts in turn, with load
    python scripts/stress_hosts.py --processes 20 --hosts fmpy,master --load test

Each process loads FMUs of ``build/fmus`` (``microraptor build`` first) under one host:

- ``fmpy``: ``fmpy.simulate_fmu`` on the four FMUs in turn, in one process;
- ``master``: ``microraptor run`` on a short Example 1, and every other time a run whose
  Plant refuses its mass at initialisation (exit 1, the instance left as FMI 2.0 says
  after ``fmi2Fatal``: it stays loaded until the process ends);
- ``native``: the C host of the tests (no Python of its own; pythonfmu starts the
  interpreter), on each FMU in turn;
- ``libcosim``: libcosimpy on the Example 1 archive;
- ``ecos``: ecospy on the same archive, where it is installed (``--ecos-path``: a folder
  holding ecospy, for an ecospy installed apart from the project's packages; it needs
  the system's libtbb).

Beside them, until the last process ends, other processes of the project run in a loop
(``--load``): a build of the FMUs into a folder of their own, a two-run campaign, and a
test subset, all sharing one library cache (``MICRORAPTOR_CACHE_DIR``) and one temporary
folder (``TMPDIR``) with the stressed processes.  Every exit is counted by what it was: the
expected status, another status, or a signal (an abort, a segmentation fault).  The exit
status is 1 when any process ended by a signal or with an unexpected status.
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FMUS = ROOT / "build" / "fmus"
ARCHIVE = ROOT / "build" / "ssp" / "example1_strategy1.ssp"
ORDER = ("Plant", "Scenario", "Controller", "Allocator")
STOP = 0.3  # s of simulated time a stressed process runs
HOSTS = ("fmpy", "master", "native", "libcosim", "ecos")
LOADS = ("build", "campaign", "test")


@dataclass(frozen=True)
class Job:
    host: str
    argv: list[str]
    expected: int  # exit status
    env: dict[str, str] | None = None


def _python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def fmpy_job(_: int) -> Job:
    fmus = [str(FMUS / f"{n}.fmu") for n in ORDER]
    return Job("fmpy", _python(f"import fmpy\nfor f in {fmus!r}:\n"
                               f"    fmpy.simulate_fmu(f, stop_time={STOP}, step_size=0.01)"), 0)


def master_job(k: int) -> Job:
    argv = [sys.executable, "-m", "orchestration.cli", "run", str(ARCHIVE), "--stop-time", str(STOP),
            "--output-file", "r.csv", "--no-progress", "--quiet"]
    if k % 2:
        return Job("master", [*argv, "--start", "Plant.mass.m=-1"], 1)
    return Job("master", argv, 0)


def libcosim_job(_: int) -> Job:
    return Job("libcosim", [sys.executable, "-m", "orchestration.libcosim_run", str(ARCHIVE.with_suffix("")),
                            str(STOP), "out.npz", "Plant.x"], 0)


def ecos_job(path: str) -> Callable[[int], Job]:
    """ecospy (``path``: a folder it imports from, beside this Python's packages, which the FMUs need)."""
    code = ("from ecospy import EcosSimulation\n"
            f"sim = EcosSimulation(0.01, {str(ARCHIVE)!r})\n"
            f"sim.init()\nsim.step_until({STOP})\nsim.terminate()\nsim.free()\n")
    env = {"PYTHONPATH": path} if path else None
    return lambda _: Job("ecos", _python(code), 0, env)


class NativeHost:
    """The tests' C host, compiled once, with the environment the FMUs' documentation makes."""

    def __init__(self, work: Path) -> None:
        sys.path.insert(0, str(ROOT / "tests"))
        from native_host.native import compile_host, documented_environment

        from fmus.build import RUNTIME_CONTRACT

        self.exe = compile_host(work)
        self.env = documented_environment(RUNTIME_CONTRACT, Path(sys.executable).parent)

    def job(self, k: int) -> Job:
        fmu = FMUS / f"{ORDER[k % len(ORDER)]}.fmu"
        code = ("import os, sys; sys.path.insert(0, sys.argv[1]); from pathlib import Path\n"
                "from native_host.native import run_native\n"
                "r = run_native(Path(sys.argv[2]), Path(sys.argv[3]), Path.cwd(), dict(os.environ), 30, 0.01)\n"
                "sys.stderr.write(r.log[-2000:])\n"
                "if r.returncode < 0:  # die as the host died, so the count sees the signal\n"
                "    import signal; signal.signal(-r.returncode, signal.SIG_DFL); os.kill(os.getpid(), -r.returncode)\n"
                "sys.exit(r.returncode)")
        return Job("native", _python(code) + [str(ROOT / "tests"), str(self.exe), str(fmu)], 0, self.env)


def have(module: str, path: str = "") -> bool:
    env = {**os.environ, "PYTHONPATH": path} if path else None
    return subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, env=env).returncode == 0


def load_commands(work: Path) -> dict[str, list[str]]:
    return {
        "build": [sys.executable, "-m", "orchestration.build", "--fmu-out", str(work / "load_fmus"),
                  "--ssp-out", str(work / "load_ssp")],
        "campaign": [sys.executable, "-m", "orchestration.cli", "campaign", "run",
                     str(ROOT / "campaigns" / "example1_seeds.toml"), "--runs", "2", "--workers", "1",
                     "--stop-time", "5", "--output-dir", str(work / "load_campaign"), "--no-progress", "--no-report"],
        "test": [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "tests/test_codegen.py"],
    }


def describe(code: int) -> str:
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"status {code}"


def run_one(job: Job, work: Path, k: int, env: dict[str, str], timeout: float) -> tuple[Job, int, str]:
    d = work / f"p{k:04d}"
    d.mkdir()
    e = {**env, **(job.env or {})}
    e["TMPDIR"], e["MICRORAPTOR_CACHE_DIR"] = env["TMPDIR"], env["MICRORAPTOR_CACHE_DIR"]  # shared with the load
    try:
        proc = subprocess.run(job.argv, cwd=d, env=e, capture_output=True, text=True, timeout=timeout)
        code, tail = proc.returncode, proc.stderr[-1500:]
    except subprocess.TimeoutExpired:
        code, tail = -999, f"timed out after {timeout:g} s"
    if code == job.expected:
        shutil.rmtree(d, ignore_errors=True)
    return job, code, tail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--processes", type=int, default=200)
    ap.add_argument("--parallel", type=int, default=2, help="stressed processes at a time")
    ap.add_argument("--hosts", default=",".join(HOSTS), help="comma-separated, of " + ", ".join(HOSTS))
    ap.add_argument("--load", default=",".join(LOADS), help="comma-separated, of " + ", ".join(LOADS) + "; '' for none")
    ap.add_argument("--timeout", type=float, default=600.0, help="s, a stressed process's limit")
    ap.add_argument("--ecos-path", default="", help="a folder from which ecospy imports (default: this Python's)")
    ap.add_argument("--keep", type=Path, help="folder for the work (default: a temporary one, removed if all is well)")
    a = ap.parse_args(argv)
    if not all((FMUS / f"{n}.fmu").is_file() for n in ORDER) or not ARCHIVE.is_file():
        print("stress: build the FMUs first: microraptor build", file=sys.stderr)
        return 2
    work = Path(a.keep or tempfile.mkdtemp(prefix="stress_hosts_"))
    (work / "tmp").mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(TMPDIR=str(work / "tmp"), MICRORAPTOR_CACHE_DIR=str(work / "cache"))
    wanted = [h for h in a.hosts.split(",") if h]
    makers = {"fmpy": fmpy_job, "master": master_job, "libcosim": libcosim_job}
    if "native" in wanted:
        makers["native"] = NativeHost(work).job
    if "ecos" in wanted:
        if have("ecospy", a.ecos_path):
            makers["ecos"] = ecos_job(a.ecos_path)
        else:
            print("stress: ecospy is not installed here: the ecos host is left out", file=sys.stderr)
    if "libcosim" in wanted and not have("libcosimpy"):
        print("stress: libcosimpy is not installed here: the libcosim host is left out", file=sys.stderr)
        makers.pop("libcosim")
    hosts = [h for h in wanted if h in makers]
    jobs = [makers[h](k) for k, h in zip(range(a.processes), itertools.cycle(hosts), strict=False)]

    loads = [n for n in a.load.split(",") if n]
    commands = load_commands(work)
    background: dict[str, subprocess.Popen[bytes]] = {}
    load_runs: Counter[str] = Counter()

    def keep_loading() -> None:
        for name in loads:
            p = background.get(name)
            if p is None or p.poll() is not None:
                if p is not None:
                    load_runs[f"{name} {describe(p.returncode)}"] += 1
                background[name] = subprocess.Popen(commands[name], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                                    stderr=subprocess.DEVNULL)

    t0 = time.monotonic()
    outcomes: Counter[tuple[str, str]] = Counter()
    bad: list[tuple[int, Job, int, str]] = []
    try:
        keep_loading()
        with ThreadPoolExecutor(max_workers=a.parallel) as pool:
            futures = [pool.submit(run_one, j, work, k, env, a.timeout) for k, j in enumerate(jobs)]
            for k, fut in enumerate(futures):
                while not fut.done():
                    keep_loading()
                    time.sleep(0.5)
                job, code, tail = fut.result()
                ok = code == job.expected
                outcomes[(job.host, "expected " + describe(code) if ok else describe(code))] += 1
                if not ok:
                    bad.append((k, job, code, tail))
                    print(f"process {k} ({job.host}): {describe(code)}, expected {describe(job.expected)}\n{tail}",
                          file=sys.stderr)
    finally:
        for p in background.values():
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=60)
    wall = time.monotonic() - t0
    print(f"{len(jobs)} processes under {', '.join(hosts)} in {wall:.0f} s, beside {', '.join(loads) or 'nothing'}")
    for (host, what), n in sorted(outcomes.items()):
        print(f"  {host:9s} {what:24s} {n}")
    signals = sum(n for (_, what), n in outcomes.items() if not what.startswith(("expected", "status")))
    print(f"ended by a signal: {signals}; other unexpected status: {len(bad) - signals}")
    if load_runs:
        print("load processes: " + ", ".join(f"{k}: {n}" for k, n in sorted(load_runs.items())))
    if not bad and a.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    else:
        print(f"work kept in {work}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
