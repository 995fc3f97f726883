"""``handeye simulate``: render a calibration session of a virtual rig, with ground truth."""

from __future__ import annotations

from pathlib import Path

import click

from handeye_cli.app.common import handle_errors
from handeye_cli.core.errors import UsageError
from handeye_cli.core.model import SETUPS


def _image_size(value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError as err:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 1280x960, got {value!r}") from err
    if w < 64 or h < 64:
        raise click.BadParameter(f"image size {value} is too small (at least 64x64)")
    return w, h


@click.command()
@click.argument("out_dir", type=click.Path(path_type=Path))
@click.option("--setup", type=click.Choice(SETUPS), default="eye-in-hand", show_default=True)
@click.option("--poses", "n_poses", type=click.IntRange(min=3), default=20, show_default=True, help="Number of images.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--image-size", default="1280x960", show_default=True, help="WIDTHxHEIGHT in pixels.")
@click.option(
    "--robot-noise-mm", type=click.FloatRange(min=0), default=0.1, show_default=True, help="1-sigma per axis."
)
@click.option(
    "--robot-noise-deg", type=click.FloatRange(min=0), default=0.01, show_default=True, help="1-sigma per axis."
)
@click.option(
    "--bad-poses",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Robot poses to make grossly wrong (4-8 mm, 1.5-3 deg).",
)
@click.option(
    "--blur-px",
    type=click.FloatRange(min=0),
    default=0.6,
    show_default=True,
    help="Optical blur, 1-sigma of the point spread in pixels.",
)
@click.option(
    "--sensor-noise",
    type=click.FloatRange(min=0),
    default=2.0,
    show_default=True,
    help="Sensor noise, 1-sigma in grey levels of 255 (8 with --blur-px 1 is about as noisy as good real images).",
)
@click.option(
    "--board", type=click.Path(path_type=Path), help="Board file (default: ChArUco 10x7, 30 mm, DICT_5X5_100)."
)
@click.option(
    "--jobs", "-j", type=click.IntRange(min=0), default=0, show_default=True, help="Render processes; 0 = all cores."
)
@handle_errors
def simulate(
    out_dir: Path,
    setup: str,
    n_poses: int,
    seed: int,
    image_size: str,
    robot_noise_mm: float,
    robot_noise_deg: float,
    bad_poses: int,
    blur_px: float,
    sensor_noise: float,
    board: Path | None,
    jobs: int,
) -> None:
    """Render a photo-like calibration session of a virtual rig, with its ground truth.

    Writes OUT_DIR/images/, robot.csv, board.yaml, camera.yaml, session.yaml and
    ground_truth.yaml (the true transform and target in the result file's schema).
    """
    from handeye_cli.io.board_file import load_board
    from handeye_cli.pipeline.simulate import ImageQuality, simulate_session

    size = _image_size(image_size)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise UsageError(f"{out_dir} exists and is not empty: choose a new folder")
    board_obj = load_board(board) if board else None
    sim = simulate_session(
        out_dir,
        setup=setup,
        n_poses=n_poses,
        seed=seed,
        image_size=size,
        robot_noise_mm=robot_noise_mm,
        robot_noise_deg=robot_noise_deg,
        bad_poses=bad_poses,
        board=board_obj,
        jobs=jobs or None,
        quality=ImageQuality(blur_px=blur_px, sensor_noise=sensor_noise),
    )
    click.echo(f"wrote {n_poses} images ({size[0]}x{size[1]}, {setup}) and ground_truth.yaml to {out_dir}")
    if sim.bad_poses:
        click.echo(f"planted {len(sim.bad_poses)} bad robot poses (listed in ground_truth.yaml)")
