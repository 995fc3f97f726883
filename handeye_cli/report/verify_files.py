"""``handeye verify`` as one function: a result file and a session in, the asked-for files out.

:func:`verify_files` opens the session (:func:`handeye_cli.pipeline.session_input.open_session`:
a folder, images and a pose file, or a ROS bag), refuses an output that is one of its
inputs before any work, verifies (:func:`handeye_cli.pipeline.verify.verify_opened`) and
writes what was asked for: the figures as YAML (:mod:`handeye_cli.report.verify_report`),
overlays (:mod:`handeye_cli.report.overlays`) and the HTML report
(:mod:`handeye_cli.report.html`). It sits in the report layer because it writes the
report; the command only parses options, calls it and prints.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import field
from pathlib import Path

from handeye_cli.core.errors import option
from handeye_cli.core.records import record
from handeye_cli.io.result_file import load_result
from handeye_cli.pipeline.session_input import PathLike, SessionInput, check_output_files, open_session
from handeye_cli.pipeline.verify import SessionVerification, VerifyChecks, verify_opened
from handeye_cli.report.html import write_html_report
from handeye_cli.report.overlays import check_overlay_dir, overlay_images, write_overlays
from handeye_cli.report.verify_report import write_report_yaml


@record
class VerifyOutputs:
    """The files ``handeye verify`` writes (None: not written).

    Attributes
    ----------
    output : the figures as YAML (report.yaml, keys in docs/verify.md).
    overlays : a folder of ``<image>_overlay.png``.
    report : a self-contained HTML page.
    """

    output: Path | None = None
    overlays: Path | None = None
    report: Path | None = None

    def files(self) -> list[tuple[str, Path | None]]:
        """(setting, path) of each output file, for the checks before any work."""
        return [(option("output"), self.output), (option("report"), self.report)]


@record
class VerifiedFiles:
    """What :func:`verify_files` did: the verification, and one line per file written."""

    verification: SessionVerification
    written: list[str] = field(default_factory=list)


def verify_files(result_file: PathLike, session: SessionInput | PathLike | None = None,
                 check: VerifyChecks | None = None, outputs: VerifyOutputs | None = None, jobs: int | None = None,
                 progress: Callable[[int, int], None] | None = None) -> VerifiedFiles:
    """Verify a result on a session and write the YAML figures, overlays and HTML report asked for.

    Parameters are those of :func:`handeye_cli.pipeline.verify.verify_session` (the
    thresholds in ``check``), plus the files to write (``outputs``). For a bag, the
    answer names the bag as its images folder and pose file.
    """
    check = check or VerifyChecks()
    out = outputs or VerifyOutputs()
    check_output_files(out.files())
    result = load_result(result_file)
    with open_session(SessionInput.of(session), out.files(), result.path.parent) as opened:
        opened.refuse_overwriting(out.files(), also_read=[result.path])
        sv = verify_opened(result, opened, check, jobs, progress)
        written = []
        if out.overlays is not None:
            check_overlay_dir(out.overlays, sv.images_dir)
        drawn = overlay_images(sv) if (out.overlays is not None or out.report is not None) else None
        if out.output is not None:
            write_report_yaml(out.output, sv)
            written.append(f"wrote {out.output}")
        if out.overlays is not None:
            files = write_overlays(out.overlays, sv, drawn)
            written.append(f"wrote {len(files)} overlays to {out.overlays}")
        if out.report is not None:
            write_html_report(out.report, sv, drawn)
            written.append(f"wrote {out.report}")
    return VerifiedFiles(sv, written)
