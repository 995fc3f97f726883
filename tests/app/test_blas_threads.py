"""The command line runs numpy's BLAS on one thread (set before numpy loads); a user's setting is kept."""

from __future__ import annotations

import os
import subprocess
import sys

PROBE = (
    "import os, sys\n"
    "import handeye_cli.app.cli\n"
    "import numpy as np\n"
    "np.ones((400, 400)) @ np.ones((400, 400))\n"  # OpenBLAS starts its threads when it loads
    "print(os.environ.get('OPENBLAS_NUM_THREADS'), len(os.listdir('/proc/self/task')))\n"
)


def _probe(extra: dict[str, str]) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    env.update(extra)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True, timeout=60)
    return out.stdout.split()


def test_the_command_line_runs_blas_on_one_thread_unless_the_user_set_a_count():
    value, threads = _probe({})
    assert value == "1"
    assert threads == "1"  # no BLAS worker threads beside the main one
    assert _probe({"OPENBLAS_NUM_THREADS": "2"})[0] == "2"
