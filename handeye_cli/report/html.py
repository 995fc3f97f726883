"""The HTML report of ``handeye verify --report``: one self-contained page.

The page is ``template.html`` beside this module (a :class:`string.Template`) filled by
:func:`render_html`. The template holds the layout, the CSS and the fixed prose; each
``$placeholder`` is filled with markup built by one small function here:

* ``$summary_rows``: what was checked and the main figures (:func:`_summary_rows`);
* ``$error_plots``, ``$pose_plots``: the inline SVG plots of :mod:`handeye_cli.report.svg`;
* ``$image_table_head``, ``$image_table_rows``: the per-image table;
* ``$notes``, ``$skipped``: present only when there are some;
* ``$budget``: the result's error budget (:func:`_budget`), present only when it has one;
* ``$figures``: the overlays, embedded as base64 JPEG.

Placeholders that stand for whole lines (``$notes``, ``$budget``, ``$skipped``,
``$image_table_rows``, ``$figures``) sit at the end of the line before them and every line they add starts with
a newline (:func:`_lines`), so an empty one adds nothing. The page needs no network to
open: no scripts, no stylesheets, no images from elsewhere. Every string that comes from
the user's files (paths, image names, the result's method, skip reasons, notes) is
HTML-escaped.
"""

from __future__ import annotations

import base64
import math
import os
from collections.abc import Iterable
from html import escape
from importlib import resources
from string import Template

import numpy as np
from numpy.typing import NDArray

from handeye_cli._version import __version__
from handeye_cli.core.model import destination_frame
from handeye_cli.io.atomic import atomic_write_text
from handeye_cli.pipeline.verify import CrossValidation, SessionVerification, Verification
from handeye_cli.report.overlays import overlay_images
from handeye_cli.report.svg import (
    BAD_CSS,
    GOOD_CSS,
    image_anchor,
    svg_camera_poses,
    svg_error_bars,
    svg_error_histogram,
)
from handeye_cli.vision.overlays import jpeg_bytes

Image = NDArray[np.uint8]

#: Columns of the per-image table (the cross-validation column is added when there is one).
IMAGE_COLUMNS = ("#", "image", "corners", "RMS px", "max px", "mm on board", "board pose mm", "board pose deg",
                 "AX=XB mm", "AX=XB deg", "own fit px")


def _template() -> Template:
    text = resources.files("handeye_cli.report").joinpath("template.html").read_text(encoding="utf-8")
    return Template(text.removesuffix("\n"))  # the page ends at </html>, the file with a newline


def _f(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "-"


def _lines(items: Iterable[str]) -> str:
    """Each item on a line of its own, after the line the placeholder is on."""
    return "".join("\n" + item for item in items)


def _bad(v: Verification, rms_px: float) -> str:
    """The class attribute of an image's row or figure: red when above the threshold."""
    return "" if rms_px <= v.max_rms_px else ' class="bad"'


def _summary_rows(sv: SessionVerification) -> list[tuple[str, str]]:
    """(label, HTML) of each row of the summary table."""
    v = sv.verification
    res = v.result
    t_mm = res.transform[:3, 3] * 1000.0
    rows = [
        ("result", f"{escape(str(res.path))} ({escape(res.setup)}, {escape(res.method or 'method not stated')})"),
        ("session", f"{escape(str(sv.images_dir))}, poses {escape(str(sv.robot_poses))}"),
        (res.transform_name, f"translation {t_mm[0]:.2f}, {t_mm[1]:.2f}, {t_mm[2]:.2f} mm"),
        ("intrinsics", "from the result" if v.camera_source == "result" else escape(v.camera_source)),
        ("images", f"{len(v.images)} checked, {len(v.skipped)} skipped"
                   + (" (the images the result was solved from)" if v.same_images_as_solve else "")),
        ("reprojection", f"RMS <b>{v.rms_px:.3f} px</b>, max {v.max_px:.3f} px, median image "
                         f"{v.median_image_rms_px:.3f} px; {_f(v.rms_mm)} mm on the board; the images' own board "
                         f"fits: {v.pnp_rms_px:.3f} px"),
        ("board pose per image", f"{v.consistency_translation_mm:.3f} mm, {v.consistency_rotation_deg:.4f} deg RMS "
                                 f"from the result's {res.target_name}"),
        ("AX = XB", f"{_f(v.motion_translation_mm)} mm, {_f(v.motion_rotation_deg, 4)} deg RMS over {v.motions} "
                    "motions"),
        ("board pose of this session", f"{v.target_offset_translation_mm:.3f} mm, {v.target_offset_rotation_deg:.4f} "
                                       f"deg from the result's; with it the RMS is {v.refit_target_rms_px:.3f} px"),
    ]
    cv = v.cross_validation
    if cv is not None:
        kind = "leave-one-out" if cv.leave_one_out else f"{cv.folds}-fold"
        rows.append(("cross-validation", f"{kind}, re-solved on this session's images independently of the result: "
                     f"predicted RMS <b>{cv.rms_px:.3f} px</b> (max {cv.max_px:.3f} px, {_f(cv.rms_mm)} mm on the "
                     f"board) against {cv.in_sample_rms_px:.3f} px in-sample; the answer moves by "
                     f"{cv.spread_translation_mm:.3f} mm, {cv.spread_rotation_deg:.4f} deg RMS between folds"))
    return rows


def _notes(v: Verification) -> str:
    if not v.notes:
        return ""
    return _lines(['<ul class="notes" id="notes">' + "".join(f"<li>{escape(n)}</li>" for n in v.notes) + "</ul>"])


def _sigma_text(sigma: NDArray[np.float64]) -> str:
    """A (6,) 1-sigma of X (m, rad) as translation mm and rotation deg per axis."""
    t_mm, r_deg = sigma[:3] * 1000.0, np.rad2deg(sigma[3:6])
    return f"translation {', '.join(_f(v) for v in t_mm)} mm, rotation {', '.join(_f(v, 4) for v in r_deg)} deg"


def _budget(v: Verification) -> str:
    """The result's error budget: the working point's 1-sigma, its two parts, X's parts, the advice."""
    res = v.result
    budget = res.budget
    if budget is None:
        return ""
    frame = destination_frame(res.transform_name)
    p_mm, sig_mm = budget.point_cam_m * 1000.0, budget.point_sigma_m * 1000.0
    rows = [
        ("working point", f"{', '.join(_f(x, 1) for x in p_mm)} mm in the camera frame"),
        ("its 1-sigma", f"<b>{_f(budget.point_total_m * 1000.0)} mm</b> (x, y, z of {escape(frame)}: "
                        f"{', '.join(_f(x) for x in sig_mm)} mm)"),
        ("from the robot's pose error", f"{_f(budget.point_total_robot_m * 1000.0)} mm; {res.transform_name} "
                                        f"{_sigma_text(budget.x_sigma_robot)}"),
        ("from the image corners", f"{_f(budget.point_total_corners_m * 1000.0)} mm; {res.transform_name} "
                                   f"{_sigma_text(budget.x_sigma_corners)}"),
    ]
    table = "".join(f"<tr><td>{k}</td><td>{val}</td></tr>" for k, val in rows)
    return _lines([
        '<h2>Error budget</h2><p class="muted">The calibration\'s share of the error of a point located through '
        "the result (the robot's own error when it moves there adds to it), from the solve.</p>",
        f'<table class="summary" id="budget">{table}</table>',
        f'<p id="budget-advice">{escape(budget.advice)}</p>',
    ])


def _pose_plots(sv: SessionVerification) -> str:
    """The camera poses seen obliquely, then from in front of the board."""
    v, board = sv.verification, sv.board
    front = svg_camera_poses(v, board, azimuth_deg=-90.0, elevation_deg=90.0, svg_id="plot-poses-top",
                             title="Seen from in front of the board")
    return svg_camera_poses(v, board) + front


def _image_table_head(cv: CrossValidation | None) -> str:
    head = [*IMAGE_COLUMNS, "CV RMS px"] if cv else list(IMAGE_COLUMNS)
    return "".join(f'<th class="{"name" if h == "image" else ""}">{h}</th>' for h in head)


def _image_table_rows(v: Verification) -> str:
    cv = v.cross_validation
    cv_checks = {p.name: p for p in cv.predicted} if cv else {}
    rows = []
    for k, c in enumerate(v.images):
        cells = [str(k + 1), f'<a href="#{image_anchor(c.name)}">{escape(c.name)}</a>', str(c.corners),
                 _f(c.rms_px), _f(c.max_px), _f(c.rms_mm), _f(c.target_translation_mm), _f(c.target_rotation_deg, 4),
                 _f(c.motion_translation_mm), _f(c.motion_rotation_deg, 4), _f(c.pnp_rms_px)]
        if cv:
            cells.append(_f(cv_checks[c.name].rms_px) if c.name in cv_checks else "-")
        tds = "".join(f'<td class="{"name" if i == 1 else ""}">{cell}</td>' for i, cell in enumerate(cells))
        rows.append(f"<tr{_bad(v, c.rms_px)}>{tds}</tr>")
    return _lines(rows)


def _skipped(v: Verification) -> str:
    if not v.skipped:
        return ""
    items = "".join(f"<li>{escape(n)}: {escape(r)}</li>" for n, r in v.skipped.items())
    return _lines([f'<h2>Skipped</h2><ul id="skipped">{items}</ul>'])


def _jpeg_data_uri(img: Image) -> str:
    return "data:image/jpeg;base64," + base64.b64encode(jpeg_bytes(img)).decode("ascii")


def _figures(v: Verification, overlays: dict[str, Image]) -> str:
    """One figure per overlay, in image order, numbered as in the table."""
    figures = []
    for k, c in enumerate(v.images):
        if c.name not in overlays:
            continue
        figures.append(f'<figure id="{image_anchor(c.name)}"{_bad(v, c.rms_px)}><img alt="{escape(c.name)} overlay" '
                       f'src="{_jpeg_data_uri(overlays[c.name])}"><figcaption>{k + 1}. {escape(c.name)}: '
                       f"RMS {c.rms_px:.3f} px, max {c.max_px:.3f} px</figcaption></figure>")
    return _lines(figures)


def render_html(sv: SessionVerification, overlays: dict[str, Image] | None = None) -> str:
    """The self-contained HTML report (plots as inline SVG, overlays as base64 JPEG).

    Parameters
    ----------
    sv : the verification.
    overlays : name -> BGR image from :func:`handeye_cli.report.overlays.overlay_images`,
        when already drawn (they are drawn here otherwise).
    """
    v = sv.verification
    imgs = overlays if overlays is not None else overlay_images(sv)
    return _template().substitute(
        good_css=GOOD_CSS, bad_css=BAD_CSS, result_name=escape(v.result.path.name), verdict=v.verdict,
        verdict_line=escape(v.verdict_line),
        summary_rows="".join(f"<tr><td>{k}</td><td>{val}</td></tr>" for k, val in _summary_rows(sv)),
        notes=_notes(v), budget=_budget(v), error_plots=svg_error_bars(v) + svg_error_histogram(v),
        pose_plots=_pose_plots(sv), image_table_head=_image_table_head(v.cross_validation),
        image_table_rows=_image_table_rows(v), skipped=_skipped(v), figures=_figures(v, imgs), version=__version__)


def write_html_report(path: str | os.PathLike[str], sv: SessionVerification,
                      overlays: dict[str, Image] | None = None) -> None:
    """Write the HTML report atomically."""
    atomic_write_text(path, render_html(sv, overlays))
