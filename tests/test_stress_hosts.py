"""A short run of ``scripts/stress_hosts.py``: fresh processes hosting the FMUs end as they should.

Every process that ever hosted one of our FMUs used to write into freed memory at exit
(pythonfmu's library destructor resetting a static the exit handlers had destroyed),
which glibc caught now and then as "corrupted double-linked list" (SIGABRT).  Twenty
processes under three hosts, beside a campaign of the project, must all end with their
expected status and none by a signal; the 200-process run is the script's default.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from fmu_driver import fresh_env

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.fmu
def test_twenty_processes_under_three_hosts_beside_a_campaign_end_without_a_signal(tmp_path: Path) -> None:
    """The FMUs of ``build/fmus`` (the README's test command builds them first)."""
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "stress_hosts.py"), "--processes", "20",
                           "--hosts", "fmpy,master,native", "--load", "campaign", "--keep", str(tmp_path / "work")],
                          cwd=ROOT, env=fresh_env(), capture_output=True, text=True, timeout=900)
    report = proc.stdout + proc.stderr
    assert "ended by a signal: 0; other unexpected status: 0" in proc.stdout, report
    assert proc.returncode == 0, report
    for host in ("fmpy", "master", "native"):
        assert f"  {host}" in proc.stdout, report
