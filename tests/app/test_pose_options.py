"""The pose-source options of the commands (:mod:`handeye_cli.app.pose_options`): parsed, checked, passed on."""

from __future__ import annotations

import math
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from handeye_cli.app.common import handle_errors
from handeye_cli.app.pose_options import pose_source_options
from handeye_cli.core.still import SpeedLimit
from handeye_cli.io.poses import write_robot_csv
from handeye_cli.pipeline.poses import PoseSourceOptions, load_poses_for_images

SEEN: list[PoseSourceOptions] = []


@click.command()
@click.argument("images", type=click.Path(path_type=Path))
@click.argument("poses", type=click.Path(path_type=Path))
@pose_source_options
@handle_errors
def probe(images: Path, poses: Path, pose_options: PoseSourceOptions) -> None:
    """A command wired as handeye solve is meant to be: options -> load_poses_for_images."""
    SEEN.append(pose_options)
    files = sorted(images.glob("*.png"))
    result, notes, skipped = load_poses_for_images(files, poses, None, pose_options)
    click.echo(f"{len(result.image_names)} poses, {len(skipped)} skipped")
    for note in notes:
        click.echo(f"note: {note}")


def test_options_reach_the_command(tmp_path):
    (tmp_path / "img").mkdir()
    for name in ("a.png", "b.png"):
        (tmp_path / "img" / name).write_bytes(b"not really a png")
    write_robot_csv(tmp_path / "robot.csv", ["a.png", "b.png"], np.array([[0.4, 0, 0.3, 0, 3, 0]] * 2))
    SEEN.clear()
    res = CliRunner().invoke(probe, [str(tmp_path / "img"), str(tmp_path / "robot.csv"), "--euler", "ZYX",
                                     "--pose-units", "mm", "--time-offset", "-12.5", "--max-speed", "2,0.5",
                                     "--image-time-regex", r"(?P<t>\d+)"])
    # --euler ZYX on an x,y,z,rx,ry,rz file reads rx,ry,rz as Euler angles; mm: 0.4 mm is refused
    assert res.exit_code == 1 and "every position is within" in res.stderr
    opts = SEEN[-1]
    assert (opts.euler, opts.pose_units, opts.time_offset) == ("ZYX", "mm", -12.5)
    assert opts.max_speed == SpeedLimit(0.002, math.radians(0.5))
    SEEN.clear()
    res = CliRunner().invoke(probe, [str(tmp_path / "img"), str(tmp_path / "robot.csv"), "--time-offset", "auto"])
    assert res.exit_code == 0, res.output + res.stderr
    assert SEEN[-1].time_offset == "auto" and SEEN[-1].max_speed == SpeedLimit()
    assert "2 poses, 0 skipped" in res.output
    assert "not used" in res.output  # per-image file: the time options are said to be unused


@pytest.mark.parametrize(
    "args, message",
    [
        (["--time-offset", "soon"], "expected seconds"),
        (["--max-speed", "fast"], "expected MM_PER_S"),
        (["--max-speed", "5,-1"], "must be positive"),
        (["--euler", "xYz"], "all lower case"),
        (["--pose-format", "json"], "'json' is not one of"),
        (["--pose-field", "tcp"], "'tcp' is not one of"),
    ],
)
def test_bad_option_values_exit_2_with_one_line(tmp_path, args, message):
    res = CliRunner().invoke(probe, [str(tmp_path), str(tmp_path / "x.csv"), *args])
    assert res.exit_code == 2
    assert message in res.stderr and "Traceback" not in res.stderr
