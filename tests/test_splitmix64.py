"""The disturbance's generator: SplitMix64 in Python (the core) and in C (the native twins), equal.

The native twins draw the Eq. 22 factors in C; a flight through them matches the Python
FMUs only if both forms give the same words, so the C header is compiled here and its
words compared with the core's on a million draws of several seeds.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

import pytest

from microraptor.scenario import Eq22Disturbance, default_scenario_data
from microraptor.splitmix64 import MASK, draw_u64, uniform

ROOT = Path(__file__).resolve().parents[1]
HEADER = ROOT / "fmus" / "native" / "splitmix64.h"
N = 1_000_000
SEEDS = (0, 1, 42, MASK)

PROGRAM = r"""
#include <stdio.h>
#include <stdlib.h>
#include "splitmix64.h"
int main(int argc, char **argv) {
    uint64_t seed = strtoull(argv[1], NULL, 10), n = strtoull(argv[2], NULL, 10);
    for (uint64_t i = 0; i < n; i++) {
        uint64_t w = splitmix64_draw(seed, i);
        double u = splitmix64_uniform(seed, i);
        fwrite(&w, sizeof w, 1, stdout);
        fwrite(&u, sizeof u, 1, stdout);
    }
    return 0;
}
"""


def test_reference_words():
    # the first words of seed 1234567, as the generator's reference implementation prints them
    assert [draw_u64(1234567, i) for i in range(5)] == [
        6457827717110365317, 3203168211198807973, 9817491932198370423, 4593380528125082431,
        16408922859458223821]


def test_uniform_is_the_high_53_bits():
    for i in range(1000):
        u = uniform(7, i)
        assert 0.0 <= u < 1.0
        assert u == (draw_u64(7, i) >> 11) / 2.0**53


@pytest.fixture(scope="module")
def c_draws(tmp_path_factory) -> Path:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler on PATH")
    d = tmp_path_factory.mktemp("splitmix")
    (d / "draws.c").write_text(PROGRAM)
    exe = d / "draws"
    subprocess.run([cc, "-O2", "-std=c99", "-I", str(HEADER.parent), str(d / "draws.c"), "-o", str(exe)],
                   check=True)
    return exe


@pytest.mark.parametrize("seed", SEEDS)
def test_c_equals_python_on_a_million_draws(c_draws, seed):
    raw = subprocess.run([str(c_draws), str(seed), str(N)], check=True, capture_output=True).stdout
    assert len(raw) == 16 * N
    for i, (w, u) in enumerate(struct.iter_unpack("<Qd", raw)):
        if w != draw_u64(seed, i) or u != uniform(seed, i):
            pytest.fail(f"seed {seed}, draw {i}: C gives {w} / {u!r}, Python {draw_u64(seed, i)} / "
                        f"{uniform(seed, i)!r}")


def test_disturbance_factors_are_draws_3k_to_3k_plus_2():
    data = default_scenario_data().disturbance
    d = Eq22Disturbance(data, 5)
    for k in (0, 1, 93):
        t = k * data.hold + 0.5
        assert d.factors(t) == tuple(uniform(5, 3 * k + i) for i in range(3))
