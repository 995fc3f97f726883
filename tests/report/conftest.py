"""Fixtures of the report tests: a solved result, a result 5 mm off, and a verify run with every output."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.verify import verify
from handeye_cli.io.result_file import transform_block
from handeye_cli.pipeline.verify import SessionVerification, verify_session


def run(*args: object):
    return CliRunner().invoke(verify, [str(a) for a in args])


@pytest.fixture(scope="package")
def solved(solved_eye_in_hand) -> Path:
    """The result of solving the shared eye-in-hand session (tests/conftest.py)."""
    return solved_eye_in_hand


@pytest.fixture(scope="package")
def bad_result(tmp_path_factory, solved) -> Path:
    """The solved result with its translation moved by 5 mm: every image fails."""
    data = yaml.safe_load(solved.read_text())
    m = np.array(data["transform"]["matrix"])
    m[:3, 3] += [0.0, 0.005, 0.0]
    data["transform"] = transform_block(data["transform"]["name"], m)
    out = tmp_path_factory.mktemp("bad") / "bad.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


@pytest.fixture(scope="package")
def report_run(tmp_path_factory, solved, eye_in_hand_session):
    """``handeye verify --cv 5 --report --overlays -o``: (output folder, CliRunner result)."""
    out = tmp_path_factory.mktemp("report")
    res = run(
        solved,
        eye_in_hand_session,
        "--cv",
        "5",
        "--report",
        out / "report.html",
        "--overlays",
        out / "overlays",
        "-o",
        out / "report.yaml",
    )
    assert res.exit_code == 0, res.output + res.stderr
    return out, res


@pytest.fixture(scope="package")
def verified(solved, eye_in_hand_session) -> SessionVerification:
    """The library's verification of the solved result, with 5-fold cross-validation."""
    return verify_session(solved, eye_in_hand_session, cv_folds=5, jobs=2)
