"""Checks of a capture session folder, shared by the capture tests."""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml
from click.testing import CliRunner

from handeye_cli.io.poses import read_robot_csv


def csv_rows(session: Path) -> list[dict]:
    with open(session / "robot.csv", newline="") as stream:
        return list(csv.DictReader(stream))


def assert_readable_session(session: Path, n: int) -> None:
    """robot.csv, images/, board.yaml and session.yaml agree and are what solve reads."""
    poses = read_robot_csv(session / "robot.csv")
    assert poses.image_names is not None and len(poses.image_names) == n
    for name in poses.image_names:
        assert (session / "images" / name).is_file()
    meta = yaml.safe_load((session / "session.yaml").read_text())
    assert meta["setup"] == "eye-in-hand"
    assert [s["image"] for s in meta["samples"]] == poses.image_names
    assert (session / "board.yaml").is_file()
    assert not list(session.rglob("*.tmp"))


def session_files(session: Path) -> dict[str, bytes]:
    """Every file of a session folder (its path inside the folder -> its bytes)."""
    return {str(p.relative_to(session)): p.read_bytes() for p in sorted(session.rglob("*")) if p.is_file()}


def edit_session_yaml(session: Path, edit: Callable[[dict], object]) -> None:
    """Change session.yaml as a user's editor would: read it, ``edit`` the mapping in place, write it back."""
    path = session / "session.yaml"
    meta = yaml.safe_load(path.read_text())
    edit(meta)
    path.write_text(yaml.safe_dump(meta, sort_keys=False))


def solve_error_mm_deg(session: Path, truth: np.ndarray) -> tuple[float, float, str]:
    """``handeye solve SESSION`` (one thread): its transform's distance from ``truth`` (mm, deg), its output."""
    from handeye_cli.app.cli import main
    from handeye_cli.core.geometry import transform_difference

    solved = CliRunner().invoke(main, ["solve", str(session), "--jobs", "1"])
    assert solved.exit_code == 0, solved.output + solved.stderr
    result = yaml.safe_load((session / "handeye.yaml").read_text())
    metres, radians = transform_difference(np.array(result["transform"]["matrix"]), truth)
    return metres * 1000.0, float(np.degrees(radians)), solved.output
