"""``handeye verify`` as one function: a result file and a session in, the asked-for files out.

:func:`verify_files` runs :func:`handeye_cli.pipeline.verify.verify_session` (which refuses
an output that is one of its inputs before any work) and writes what was asked for: the
figures as YAML (:mod:`handeye_cli.report.verify_report`), overlays (:mod:`handeye_cli.report.overlays`)
and the HTML report (:mod:`handeye_cli.report.html`). It sits in the report layer because
it writes the report; the command only parses options, calls it and prints.

A ROS bag as the session (:mod:`handeye_cli.pipeline.bags`) is extracted into a temporary
session folder, verified there like any session, and the folder removed afterwards.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from handeye_cli.io.atomic import refuse_overwriting_inputs
from handeye_cli.io.bags import bag_files
from handeye_cli.pipeline.bags import BagOptions, check_bag_arguments, extracted_bag
from handeye_cli.pipeline.poses import PoseSourceOptions
from handeye_cli.pipeline.verify import SessionVerification, verify_session
from handeye_cli.report.html import write_html_report
from handeye_cli.report.overlays import check_overlay_dir, overlay_images, write_overlays
from handeye_cli.report.verify_report import write_report_yaml


@dataclass(frozen=True)
class VerifiedFiles:
    """What :func:`verify_files` did: the verification, and one line per file written."""

    verification: SessionVerification
    written: list[str] = field(default_factory=list)


def verify_files(
    result_file: str | os.PathLike[str],
    first: str | os.PathLike[str] | None = None,
    robot_poses: str | os.PathLike[str] | None = None,
    *,
    board: str | os.PathLike[str] | None = None,
    camera: str | os.PathLike[str] | None = None,
    max_rms_px: float | None = None,
    cv_folds: int | str | None = None,
    pose_options: PoseSourceOptions | None = None,
    output: str | os.PathLike[str] | None = None,
    overlays: str | os.PathLike[str] | None = None,
    report: str | os.PathLike[str] | None = None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    bag_options: BagOptions | None = None,
) -> VerifiedFiles:
    """Verify a result on a session and write the YAML figures, overlays and HTML report asked for.

    Parameters are those of :func:`handeye_cli.pipeline.verify.verify_session`, plus the
    outputs: ``output`` (report.yaml, keys in docs/verify.md), ``overlays`` (a folder of
    ``<image>_overlay.png``) and ``report`` (a self-contained HTML page).

    ``first`` may be a ROS bag, read as ``bag_options`` say (its board file ``board`` or
    board.yaml beside it); the answer then names the bag as its images folder.
    """
    if check_bag_arguments(first, robot_poses, bag_options):
        assert first is not None  # check_bag_arguments is True for a bag only
        refuse_overwriting_inputs([("-o", output), ("--report", report)], bag_files(first))
        with extracted_bag(first, bag_options, board=board) as bag_session:
            done = verify_files(
                result_file, bag_session.root, None, board=bag_session.board_file, camera=camera,
                max_rms_px=max_rms_px, cv_folds=cv_folds, pose_options=pose_options, output=output,
                overlays=overlays, report=report, jobs=jobs, progress=progress,
            )
        sv = done.verification
        notes = [*bag_session.notes, *map(bag_session.name_the_bag, sv.verification.notes)]
        sv = replace(sv, verification=replace(sv.verification, notes=notes), images_dir=Path(first),
                     robot_poses=Path(first))
        return VerifiedFiles(sv, done.written)
    sv = verify_session(
        result_file, first, robot_poses, board, camera, max_rms_px, cv_folds, jobs=jobs, progress=progress,
        outputs=[("-o", output), ("--report", report)], pose_options=pose_options,
    )
    written = []
    if overlays is not None:
        check_overlay_dir(Path(overlays), sv.images_dir)
    drawn = overlay_images(sv) if (overlays is not None or report is not None) else None
    if output is not None:
        write_report_yaml(output, sv)
        written.append(f"wrote {output}")
    if overlays is not None:
        files = write_overlays(overlays, sv, drawn)
        written.append(f"wrote {len(files)} overlays to {overlays}")
    if report is not None:
        write_html_report(report, sv, drawn)
        written.append(f"wrote {report}")
    return VerifiedFiles(sv, written)
