"""``handeye verify``: check a result on a session: reprojection, consistency, cross-validation, report."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from handeye_cli._version import __version__
from handeye_cli.app.advice import cli_words
from handeye_cli.app.common import FiniteFloat, handle_errors, progress_reporter
from handeye_cli.app.session_options import session_options
from handeye_cli.pipeline.figures import format_figure as _f

if TYPE_CHECKING:
    from handeye_cli.pipeline.session_input import SessionInput


@click.command()
@click.argument("result_file", metavar="RESULT.yaml", type=click.Path(path_type=Path))
@session_options(verify=True, camera_help="Camera intrinsics file (default: the intrinsics stored in the result).")
@click.option(
    "--max-rms-px",
    type=FiniteFloat(unit="px"),
    help="Exit status 1 when the overall reprojection RMS exceeds this (pixels).",
)
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), help="Write the figures as YAML (keys: docs/verify.md)."
)
@click.option(
    "--overlays",
    type=click.Path(path_type=Path),
    help="Folder for each image with detected and predicted corners, error vectors and board axes.",
)
@click.option(
    "--report", type=click.Path(path_type=Path), help="Write a self-contained HTML report with plots and overlays."
)
@click.option(
    "--cv",
    "cv_folds",
    metavar="K|loo",
    help="K-fold cross-validation on this session (solve without each fold, predict it); loo = leave-one-out.",
)
@handle_errors
def verify(
    result_file: Path,
    session: SessionInput,
    max_rms_px: float | None,
    output: Path | None,
    overlays: Path | None,
    report: Path | None,
    cv_folds: str | None,
) -> None:
    """Check a hand-eye result on a session: reprojection, consistency, AX = XB.

    For each image the board corners are projected through the robot pose, the
    result's transform and board pose and the intrinsics, and compared with the
    detected corners. Best on a session captured after the solve with the same rig;
    without a session, the result file's folder is used. Robot poses are read and
    matched to the images exactly as by handeye solve (same pose options). Exit status 1 when
    --max-rms-px is given and the overall RMS exceeds it.
    """
    from handeye_cli.pipeline.verify import VerifyChecks
    from handeye_cli.report.verify_files import VerifyOutputs, verify_files

    done = verify_files(
        result_file, session, VerifyChecks(max_rms_px, cv_folds), VerifyOutputs(output, overlays, report),
        progress=progress_reporter("detecting"),
    )
    for line in summary_lines(done.verification):
        click.echo(line)
    for line in done.written:
        click.echo(line)
    if max_rms_px is not None and not done.verification.verification.passed:
        click.get_current_context().exit(1)


def summary_lines(sv: Any) -> list[str]:
    """The human summary printed by ``handeye verify``."""
    v = sv.verification
    res = v.result
    lines = [
        f"handeye {__version__} verify: {res.setup} result {res.path} on {sv.images_dir} "
        f"({len(v.images)} images checked, {len(v.skipped)} skipped)"
    ]
    for name, reason in v.skipped.items():
        lines.append(f"  skipped {name}: {cli_words(reason)}")
    lines.append("intrinsics: " + ("from the result" if v.camera_source == "result" else v.camera_source))
    lines.append(
        f"reprojection through robot pose, {res.transform_name}, {res.target_name}: RMS {_f(v.rms_px)} px, "
        f"max {_f(v.max_px)} px ({_f(v.rms_mm)} mm on the board); the images' own board fits: {_f(v.pnp_rms_px)} px"
    )
    worst = ", ".join(f"{c.name} {_f(c.rms_px)} px" for c in v.worst_images(3))
    lines.append(f"per image: median {_f(v.median_image_rms_px)} px; worst {worst}")
    lines.append(
        f"board pose implied by each image vs {res.target_name}: {_f(v.consistency_translation_mm)} mm, "
        f"{_f(v.consistency_rotation_deg, 4)} deg RMS"
    )
    if v.motions:
        lines.append(
            f"AX = XB over {v.motions} motions: {_f(v.motion_translation_mm)} mm, "
            f"{_f(v.motion_rotation_deg, 4)} deg RMS"
        )
    cv = v.cross_validation
    if cv is not None:
        kind = "leave-one-out" if cv.leave_one_out else f"{cv.folds}-fold"
        lines.append(
            f"cross-validation ({kind}, re-solved on this session): predicted RMS {_f(cv.rms_px)} px, "
            f"max {_f(cv.max_px)} px ({_f(cv.rms_mm)} mm on the board), in-sample {_f(cv.in_sample_rms_px)} px; "
            f"the answer moves by {_f(cv.spread_translation_mm)} mm, {_f(cv.spread_rotation_deg, 4)} deg RMS "
            "between folds"
        )
    for note in v.notes:
        lines.append(f"note: {cli_words(note)}")
    lines.append(cli_words(v.verdict_line))
    return lines
