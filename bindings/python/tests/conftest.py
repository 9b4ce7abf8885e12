"""Shared fixtures of the fiblets Python tests: the repository's test data and the `fiblet`
command line (the CLI's reports are what the bindings must agree with)."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
DATA = REPO / "tests" / "data"
PEERS = DATA / "peers"
FFT_FIXTURE = REPO / "crates" / "fiblet-format" / "tests" / "fft_fixture_small.fft"
TOL_MM = 1e-4


def _missing(what: str):
    # in CI everything is installed: a missing tool is a failure, not a skip
    if os.environ.get("CI"):
        pytest.fail(f"{what} is missing (CI is set)")
    pytest.skip(f"{what} is missing")


@pytest.fixture(scope="session")
def fiblet_bin() -> str:
    cands = [os.environ.get("FIBLET_BIN"), shutil.which("fiblet"),
             str(REPO / "target" / "release" / "fiblet")]
    for c in cands:
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return c
    _missing("the fiblet command line (set FIBLET_BIN)")


@pytest.fixture(scope="session")
def run_cli(fiblet_bin):
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([fiblet_bin, *map(str, args)], check=True, capture_output=True,
                              text=True)
    return run


def assert_same_streamlines(points, offsets, expected_streamlines, tol=TOL_MM):
    """`points`/`offsets` (fiblets) against a list of (n, 3) arrays from another reader."""
    lengths = [len(s) for s in expected_streamlines]
    exp_offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.uint64)
    np.testing.assert_array_equal(offsets, exp_offsets)
    if lengths and sum(lengths):
        exp = np.concatenate([np.asarray(s, dtype=np.float64) for s in expected_streamlines])
        np.testing.assert_allclose(points, exp, rtol=0, atol=tol, equal_nan=True)
    else:
        assert len(points) == 0
