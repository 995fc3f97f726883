"""``handeye intrinsics``: calibrate the camera from a session's board images."""

from __future__ import annotations

from pathlib import Path

import click

from handeye_cli.app.advice import cli_words
from handeye_cli.app.common import handle_errors, progress_reporter


@click.command()
@click.argument("session_dir", metavar="SESSION_DIR", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(path_type=Path),
              help="Camera file to write (default: camera.yaml in SESSION_DIR; beside it when SESSION_DIR is a "
                   "session's images folder).")
@click.option("--model", type=int, default=5, show_default=True, metavar="5|8|14",
              help="Distortion coefficients: 5 (k1 k2 p1 p2 k3), 8 (rational), 14 (rational, thin prism, tilt).")
@click.option("--board", type=click.Path(path_type=Path), help="Board file (default: board.yaml in SESSION_DIR).")
@click.option("--force", is_flag=True, help="Replace an existing camera file.")
@click.option("--jobs", "-j", type=click.IntRange(min=0), default=0, show_default=True,
              help="Detection threads; 0 = all cores.")
@handle_errors
def intrinsics(session_dir: Path, output: Path | None, model: int, board: Path | None, force: bool, jobs: int) -> None:
    """Calibrate the camera (OpenCV model) from the board images in SESSION_DIR/images.

    Writes an OpenCV FileStorage camera file that `handeye solve` reads, prints the
    overall and per-image reprojection RMS and warns when the images leave the lens
    model poorly determined (image corners not covered, too few tilted views).
    SESSION_DIR may also be a folder of images with a board.yaml beside it.
    """
    from handeye_cli.pipeline.intrinsics import calibrate_session

    report, out = calibrate_session(session_dir, output, model, board, force, jobs=jobs or None,
                                    progress=progress_reporter("detecting"))
    cam = report.camera
    k = cam.camera_matrix
    w, h = cam.image_size or (0, 0)
    n_used, n_skip = len(report.images), len(report.skipped)
    click.echo(f"camera: {w}x{h}, model {report.model} coefficients, {n_used} images used, {n_skip} skipped")
    std = report.std_camera
    click.echo(f"  fx {k[0, 0]:.2f} +- {std['fx']:.2f}   fy {k[1, 1]:.2f} +- {std['fy']:.2f}   (px, 1 sigma)")
    click.echo(f"  cx {k[0, 2]:.2f} +- {std['cx']:.2f}   cy {k[1, 2]:.2f} +- {std['cy']:.2f}")
    click.echo("  distortion " + " ".join(f"{v:.6g}" for v in cam.dist_coeffs))
    click.echo(f"reprojection RMS {report.rms_px:.3f} px overall")
    for name, rms, n, tilt in zip(report.images, report.per_image_rms_px, report.corners, report.tilt_deg):
        click.echo(f"  {name}: {rms:.3f} px, {n} corners, tilt {tilt:.0f} deg")
    for name, reason in report.skipped.items():
        click.echo(f"  skipped {name}: {reason}")
    click.echo(f"coverage: corners in {100 * report.coverage_fraction:.0f}% of an {report.coverage.shape[1]}x"
               f"{report.coverage.shape[0]} grid over the image")
    for warning in report.warnings:
        click.echo(f"warning: {cli_words(warning)}")
    click.echo(f"wrote {out}")
