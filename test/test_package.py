"""Package-level behaviour: the BLAS thread default set on import."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_PRINT_BLAS_THREADS = "import vgd_ros, os; print(os.environ['OPENBLAS_NUM_THREADS'])"


@pytest.mark.parametrize(("given", "expected"), [(None, "1"), ("2", "2")])
def test_importing_vgd_ros_defaults_blas_to_one_thread_unless_set(
    given: str | None, expected: str
) -> None:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run(
        [sys.executable, "-c", _PRINT_BLAS_THREADS], env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == expected
