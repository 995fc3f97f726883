"""What ``handeye verify`` writes: the YAML report, image overlays and the HTML report.

* :func:`report_mapping` / :func:`write_report_yaml`: the machine-readable report
  (every key in docs/verify.md).
* :func:`draw_overlay` / :func:`write_overlays`: each image with its detected corners,
  the corners the result predicts, the error vectors magnified, and the board axes
  where the result puts the board (OpenCV drawing).
* :func:`render_html` / :func:`write_html_report`: one self-contained HTML file. The
  plots are inline SVG drawn here (per-image error bars, an error histogram, the camera
  poses around the board in two views); the overlays are embedded as base64 JPEG. It
  needs nothing beyond the core install and no network to open.
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli._version import __version__
from handeye_cli.core.board import Board, CharucoBoard
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import invert_transform
from handeye_cli.io.atomic import atomic_write_bytes, atomic_write_text, refuse_overwriting_inputs
from handeye_cli.io.result_file import transform_block
from handeye_cli.io.yamlio import write_yaml
from handeye_cli.pipeline.verify import ImageCheck, SessionVerification, Verification

Array = NDArray[np.float64]

FORMAT_NAME = "handeye-verify"
FORMAT_VERSION = 1

# BGR colours of the overlays, and the same as CSS colours for the legend.
DETECTED_BGR = (80, 200, 40)
PREDICTED_BGR = (60, 60, 240)
ERROR_BGR = (0, 215, 255)
AXIS_BGR = ((40, 40, 230), (60, 190, 40), (230, 120, 30))  # x red, y green, z blue
GOOD_CSS = "#2e8b57"
BAD_CSS = "#c0392b"
CV_CSS = "#e67e22"


def _num(value: float | None, digits: int = 6) -> float | None:
    """A float for YAML, rounded; None for NaN."""
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


# ------------------------------------------------------------------ report.yaml


def report_mapping(sv: SessionVerification) -> dict[str, Any]:
    """The mapping of ``report.yaml`` (keys documented in docs/verify.md)."""
    v = sv.verification
    res = v.result
    out: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "handeye_version": __version__,
        "result": str(res.path),
        "setup": res.setup,
        "transform": transform_block(res.transform_name, res.transform),
        "session": {"images": str(sv.images_dir), "robot_poses": str(sv.robot_poses)},
        "camera": {
            "source": v.camera_source,
            "image_width": v.camera.image_size[0] if v.camera.image_size else None,
            "image_height": v.camera.image_size[1] if v.camera.image_size else None,
        },
        "images": {
            "checked": len(v.images),
            "skipped": dict(v.skipped),
            "same_as_solve": v.same_images_as_solve,
        },
        "reprojection": {
            "rms_px": _num(v.rms_px),
            "max_px": _num(v.max_px),
            "median_image_rms_px": _num(v.median_image_rms_px),
            "rms_mm": _num(v.rms_mm),
            "pnp_rms_px": _num(v.pnp_rms_px),
            "refit_target_rms_px": _num(v.refit_target_rms_px),
            "worst_images": {c.name: _num(c.rms_px) for c in v.worst_images(3)},
            "per_image": {
                c.name: {
                    "rms_px": _num(c.rms_px),
                    "max_px": _num(c.max_px),
                    "rms_mm": _num(c.rms_mm),
                    "corners": c.corners,
                    "pnp_rms_px": _num(c.pnp_rms_px),
                }
                for c in v.images
            },
        },
        "consistency": {
            "translation_mm": _num(v.consistency_translation_mm),
            "rotation_deg": _num(v.consistency_rotation_deg),
            "max_translation_mm": _num(max(c.target_translation_mm for c in v.images)),
            "max_rotation_deg": _num(max(c.target_rotation_deg for c in v.images)),
            "target_offset_translation_mm": _num(v.target_offset_translation_mm),
            "target_offset_rotation_deg": _num(v.target_offset_rotation_deg),
            "session_target": transform_block(res.target_name, v.session_target),
            "per_image": {
                c.name: {"translation_mm": _num(c.target_translation_mm), "rotation_deg": _num(c.target_rotation_deg)}
                for c in v.images
            },
        },
        "ax_xb": {
            "motions": v.motions,
            "translation_mm": _num(v.motion_translation_mm),
            "rotation_deg": _num(v.motion_rotation_deg),
            "per_image": {
                c.name: {"translation_mm": _num(c.motion_translation_mm), "rotation_deg": _num(c.motion_rotation_deg)}
                for c in v.images
            },
        },
    }
    cv = v.cross_validation
    if cv is not None:
        out["cross_validation"] = {
            "folds": cv.folds,
            "leave_one_out": cv.leave_one_out,
            "rms_px": _num(cv.rms_px),
            "max_px": _num(cv.max_px),
            "rms_mm": _num(cv.rms_mm),
            "in_sample_rms_px": _num(cv.in_sample_rms_px),
            "spread_translation_mm": _num(cv.spread_translation_mm),
            "spread_rotation_deg": _num(cv.spread_rotation_deg),
            "per_image": {
                p.name: {"fold": f + 1, "rms_px": _num(p.rms_px), "max_px": _num(p.max_px), "rms_mm": _num(p.rms_mm)}
                for p, f in zip(cv.predicted, cv.fold_of)
            },
        }
    out["threshold"] = {"max_rms_px": v.max_rms_px, "given": v.threshold_given}
    out["verdict"] = v.verdict
    out["verdict_line"] = v.verdict_line
    out["notes"] = list(v.notes)
    return out


def write_report_yaml(path: str | os.PathLike[str], sv: SessionVerification) -> None:
    """Write ``report.yaml`` atomically."""
    header = "# handeye verify report. Keys: docs/verify.md. Pixels (px), millimetres (mm), degrees (deg).\n"
    write_yaml(path, report_mapping(sv), header=header)


# ------------------------------------------------------------------ overlays


def _nice(value: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``value`` (at least 1)."""
    if value <= 1.0:
        return 1.0
    exp = math.floor(math.log10(value))
    for m in (5.0, 2.0, 1.0):
        if m * 10**exp <= value:
            return m * 10**exp
    return 10.0**exp  # pragma: no cover


def error_magnification(checks: Sequence[ImageCheck], image_width: int) -> float:
    """One magnification for every overlay: the 90th-percentile error becomes ~2.5% of the width."""
    errs = np.concatenate([c.errors_px for c in checks]) if checks else np.zeros(1)
    p90 = float(np.percentile(errs, 90)) if errs.size else 0.0
    if p90 <= 0:
        return 1.0
    return min(_nice(0.025 * image_width / p90), 1000.0)


def read_color(path: Path) -> NDArray[np.uint8] | None:
    """An image as 8-bit BGR, or None when it cannot be read."""
    if not path.is_file():
        return None
    data = np.fromfile(str(path), dtype=np.uint8)
    if data.size == 0:
        return None
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


def _text(img: NDArray[np.uint8], text: str, org: tuple[int, int], scale: float, color: tuple[int, int, int]) -> None:
    """Text with a dark outline (same stroke drawn around it: OpenCV's glyph advance grows with thickness)."""
    thick = max(1, int(round(scale * 1.6)))
    x, y = org
    for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1), (0, 2), (0, -2), (2, 0), (-2, 0)):
        cv2.putText(img, text, (x + dx, y + dy), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick, cv2.LINE_AA)


def _pt(p: Array) -> tuple[int, int]:
    return int(round(float(p[0]) * 16)), int(round(float(p[1]) * 16))  # 4 fractional bits (shift=4)


def draw_overlay(
    image: NDArray[np.uint8],
    check: ImageCheck,
    camera: CameraIntrinsics,
    board: Board,
    magnification: float,
) -> NDArray[np.uint8]:
    """One image with detected corners, predicted corners, error vectors and board axes.

    Parameters
    ----------
    image : (H, W, 3) BGR or (H, W) grey image.
    check : the image's checks (detected and predicted corners).
    camera : intrinsics used for the prediction.
    board : the target (for the length of the axes).
    magnification : error vectors are drawn this many times their length.

    Returns
    -------
    (H, W, 3) BGR image.
    """
    img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    h, w = img.shape[:2]
    s = max(1.0, w / 900.0)
    lw = max(1, int(round(1.5 * s)))
    # Board axes where the result puts the board: origin at the board's outer corner.
    if not check.behind_camera:
        length = 3.0 * board.square_length
        pts3 = np.array([[0, 0, 0], [length, 0, 0], [0, length, 0], [0, 0, length]], dtype=float)
        rvec, _ = cv2.Rodrigues(check.predicted_target2cam[:3, :3])
        proj, _ = cv2.projectPoints(
            pts3, rvec, check.predicted_target2cam[:3, 3], camera.camera_matrix, camera.dist_coeffs
        )
        proj = proj.reshape(-1, 2)
        if np.all(np.isfinite(proj)) and np.all(np.abs(proj) < 4 * max(w, h)):
            for k, label in enumerate("xyz"):
                cv2.arrowedLine(img, _pt(proj[0]), _pt(proj[k + 1]), AXIS_BGR[k], lw + 1, cv2.LINE_AA, 4, 0.12)
                tip = proj[k + 1]
                _text(img, label, (int(tip[0] + 6 * s), int(tip[1] - 6 * s)), 0.6 * s, AXIS_BGR[k])
    err = check.predicted_px - check.detected_px
    for det, e, pred in zip(check.detected_px, err, check.predicted_px):
        end = det + magnification * e
        cv2.line(img, _pt(det), _pt(end), ERROR_BGR, lw, cv2.LINE_AA, 4)
        cv2.circle(img, _pt(det), int(round(5 * s * 16)), DETECTED_BGR, lw, cv2.LINE_AA, 4)
        cv2.drawMarker(
            img,
            (int(round(pred[0])), int(round(pred[1]))),
            PREDICTED_BGR,
            cv2.MARKER_CROSS,
            int(round(9 * s)),
            lw,
            cv2.LINE_AA,
        )
    # Header and legend.
    band = int(round(34 * s))
    overlay = img.copy()
    cv2.rectangle(overlay, (0, 0), (w, band), (0, 0, 0), -1)
    cv2.rectangle(overlay, (0, h - band), (w, h), (0, 0, 0), -1)
    img = cv2.addWeighted(overlay, 0.55, img, 0.45, 0)
    mm = f", {check.rms_mm:.2f} mm on the board" if math.isfinite(check.rms_mm) else ""
    _text(
        img,
        f"{check.name}  RMS {check.rms_px:.2f} px, max {check.max_px:.2f} px{mm}",
        (int(8 * s), int(band * 0.72)),
        0.6 * s,
        (255, 255, 255),
    )
    y = h - int(band * 0.3)
    x = int(8 * s)
    cv2.circle(img, (x + int(5 * s), y - int(5 * s)), int(5 * s), DETECTED_BGR, lw, cv2.LINE_AA)
    _text(img, "detected", (x + int(14 * s), y), 0.5 * s, (255, 255, 255))
    x += int(100 * s)
    cv2.drawMarker(img, (x + int(5 * s), y - int(5 * s)), PREDICTED_BGR, cv2.MARKER_CROSS, int(10 * s), lw, cv2.LINE_AA)
    _text(img, "predicted", (x + int(14 * s), y), 0.5 * s, (255, 255, 255))
    x += int(105 * s)
    cv2.line(img, (x, y - int(5 * s)), (x + int(18 * s), y - int(5 * s)), ERROR_BGR, lw + 1, cv2.LINE_AA)
    _text(img, f"error x{magnification:g}", (x + int(24 * s), y), 0.5 * s, (255, 255, 255))
    x += int(125 * s)
    _text(img, "board axes", (x, y), 0.5 * s, (255, 255, 255))
    x += int(92 * s)
    for k, label in enumerate("xyz"):
        _text(img, label, (x + int(k * 16 * s), y), 0.5 * s, AXIS_BGR[k])
    return img


def overlay_images(sv: SessionVerification) -> dict[str, NDArray[np.uint8]]:
    """Overlays of every checked image (name -> BGR image); images that cannot be read are left out."""
    v = sv.verification
    width = v.camera.image_size[0] if v.camera.image_size else 1280
    mag = error_magnification(v.images, width)
    out = {}
    for c in v.images:
        path = sv.image_paths.get(c.name, sv.images_dir / c.name)
        img = read_color(path)
        if img is not None:
            out[c.name] = draw_overlay(img, c, v.camera, sv.board, mag)
    return out


def check_overlay_dir(out_dir: Path, images_dir: Path) -> None:
    """Refuse to write overlays into the images folder (they would join the session).

    Raises
    ------
    UsageError
        ``out_dir`` is the images folder, or exists and is not a folder.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--overlays {out_dir} is a file: give a folder for the overlay images")
    if out_dir.exists() and out_dir.resolve() == images_dir.resolve():
        raise UsageError(
            f"--overlays {out_dir} is the images folder: give another folder, e.g. {out_dir.parent / 'overlays'}"
        )
    if not out_dir.exists() and not out_dir.parent.is_dir():
        raise UsageError(f"cannot create {out_dir}: folder {out_dir.parent} does not exist")


def write_overlays(
    out_dir: str | os.PathLike[str], sv: SessionVerification, overlays: dict[str, NDArray[np.uint8]] | None = None
) -> list[Path]:
    """Write ``<image stem>_overlay.png`` for every checked image into ``out_dir`` (created)."""
    out = Path(out_dir)
    check_overlay_dir(out, sv.images_dir)
    out.mkdir(exist_ok=True)
    imgs = overlays if overlays is not None else overlay_images(sv)
    refuse_overwriting_inputs(
        [("--overlays", out / f"{Path(name).stem}_overlay.png") for name in imgs],
        [sv.robot_poses, *sv.image_paths.values()],
    )
    written = []
    for name, img in imgs.items():
        ok, buf = cv2.imencode(".png", img)
        if not ok:  # pragma: no cover
            continue
        path = out / f"{Path(name).stem}_overlay.png"
        atomic_write_bytes(path, buf.tobytes())
        written.append(path)
    return written


# ------------------------------------------------------------------ SVG plots


def nice_ticks(top: float, count: int = 5) -> list[float]:
    """Round tick values from 0 to at least ``top``."""
    if not (top > 0) or not math.isfinite(top):
        top = 1.0
    raw = top / count
    exp = math.floor(math.log10(raw))
    step = next(m * 10**exp for m in (1, 2, 2.5, 5, 10) if m * 10**exp >= raw)
    n = int(math.ceil(top / step - 1e-9))
    return [round(k * step, 10) for k in range(n + 1)]


def _fmt(v: float) -> str:
    return f"{v:g}"


def _esc(text: str) -> str:
    return html.escape(text, quote=True)


def _anchor(name: str) -> str:
    return "img-" + "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def svg_error_bars(v: Verification) -> str:
    """Per-image reprojection RMS (bars), max (ticks), threshold (dashed), cross-validation (orange)."""
    checks = v.images
    cv = v.cross_validation
    cv_rms = {p.name: p.rms_px for p in cv.predicted} if cv else {}
    n = len(checks)
    slot = 30.0 if n <= 30 else max(6.0, 900.0 / n)
    left, right, top, bottom = 56.0, 20.0, 44.0, 78.0
    width = left + right + slot * n
    width = max(width, 560.0)
    plot_w = width - left - right
    slot = plot_w / max(n, 1)
    height = 320.0
    plot_h = height - top - bottom
    ymax = max([c.max_px for c in checks] + [v.max_rms_px] + list(cv_rms.values()))
    ticks = nice_ticks(ymax * 1.05)
    scale = plot_h / ticks[-1]

    def y(val: float) -> float:
        return top + plot_h - val * scale

    parts = [
        f'<svg id="plot-per-image" class="plot" xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" '
        f'height="{height:.0f}" viewBox="0 0 {width:.0f} {height:.0f}" role="img" '
        f'aria-label="reprojection error per image">'
    ]
    parts.append('<text x="10" y="16" class="title">Reprojection error per image (px)</text>')
    parts.append(
        f'<text x="10" y="31" class="tick">bar: RMS; tick: max'
        f"{'; orange: predicted by cross-validation' if cv else ''}; click a bar for its image</text>"
    )
    for t in ticks:
        parts.append(f'<line x1="{left}" x2="{width - right}" y1="{y(t):.1f}" y2="{y(t):.1f}" class="grid"/>')
        parts.append(f'<text x="{left - 6}" y="{y(t) + 4:.1f}" class="tick" text-anchor="end">{_fmt(t)}</text>')
    label_every = max(1, int(math.ceil(14.0 / slot)))
    bw = slot * (0.42 if cv else 0.7)
    for k, c in enumerate(checks):
        x0 = left + k * slot + slot * 0.15
        ok = c.rms_px <= v.max_rms_px
        title = (
            f"{c.name}: RMS {c.rms_px:.3f} px, max {c.max_px:.3f} px, {c.rms_mm:.3f} mm on the board, "
            f"{c.corners} corners"
        )
        parts.append(f'<a href="#{_anchor(c.name)}"><g class="bar"><title>{_esc(title)}</title>')
        parts.append(
            f'<rect class="rms {"ok" if ok else "bad"}" x="{x0:.1f}" y="{y(c.rms_px):.1f}" width="{bw:.1f}" '
            f'height="{max(c.rms_px * scale, 0.5):.1f}" fill="{GOOD_CSS if ok else BAD_CSS}"/>'
        )
        parts.append(
            f'<line class="max" x1="{x0:.1f}" x2="{x0 + bw:.1f}" y1="{y(c.max_px):.1f}" y2="{y(c.max_px):.1f}" '
            'stroke="#333" stroke-width="2"/>'
        )
        if c.name in cv_rms:
            parts.append(
                f'<rect class="cv" x="{x0 + bw:.1f}" y="{y(cv_rms[c.name]):.1f}" width="{bw:.1f}" '
                f'height="{max(cv_rms[c.name] * scale, 0.5):.1f}" fill="{CV_CSS}">'
                f"<title>{_esc(c.name)}: predicted by cross-validation {cv_rms[c.name]:.3f} px</title></rect>"
            )
        parts.append("</g></a>")
        if k % label_every == 0:
            cx = left + (k + 0.5) * slot
            parts.append(
                f'<text class="tick" transform="translate({cx:.1f},{top + plot_h + 10:.1f}) rotate(-55)" '
                f'text-anchor="end">{_esc(c.name)}</text>'
            )
    parts.append(
        f'<line class="threshold" x1="{left}" x2="{width - right}" y1="{y(v.max_rms_px):.1f}" '
        f'y2="{y(v.max_rms_px):.1f}" stroke="{BAD_CSS}" stroke-dasharray="6 4" stroke-width="1.5"/>'
    )
    parts.append(
        f'<text x="{width - right}" y="{y(v.max_rms_px) - 4:.1f}" class="tick" text-anchor="end" '
        f'fill="{BAD_CSS}">threshold {v.max_rms_px:g} px</text>'
    )
    parts.append(f'<line x1="{left}" x2="{left}" y1="{top}" y2="{top + plot_h}" class="axis"/>')
    parts.append(f'<line x1="{left}" x2="{width - right}" y1="{top + plot_h}" y2="{top + plot_h}" class="axis"/>')
    parts.append("</svg>")
    return "".join(parts)


def svg_error_histogram(v: Verification) -> str:
    """Histogram of the per-corner reprojection errors (and the cross-validated ones, outlined)."""
    errs = np.concatenate([c.errors_px for c in v.images])
    cv = v.cross_validation
    cv_errs = np.concatenate([p.errors_px for p in cv.predicted]) if cv else np.zeros(0)
    top_val = float(max(errs.max(), cv_errs.max() if cv_errs.size else 0.0, 1e-6))
    edges_ticks = nice_ticks(top_val, 6)
    hi = edges_ticks[-1]
    n_bins = 30
    edges = np.linspace(0.0, hi, n_bins + 1)
    counts, _ = np.histogram(errs, bins=edges)
    cv_counts = np.histogram(cv_errs, bins=edges)[0] if cv_errs.size else None
    width, height = 560.0, 320.0
    left, right, top, bottom = 56.0, 16.0, 44.0, 44.0
    plot_w, plot_h = width - left - right, height - top - bottom
    cmax = max(int(counts.max()), int(cv_counts.max()) if cv_counts is not None else 0, 1)
    yt = nice_ticks(cmax, 4)
    sx = plot_w / hi
    sy = plot_h / yt[-1]

    def px(x: float) -> float:
        return left + x * sx

    def py(c: float) -> float:
        return top + plot_h - c * sy

    parts = [
        f'<svg id="plot-histogram" class="plot" xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" '
        f'height="{height:.0f}" viewBox="0 0 {width:.0f} {height:.0f}" role="img" aria-label="error histogram">'
    ]
    parts.append(f'<text x="10" y="16" class="title">Error histogram: {errs.size} corners</text>')
    parts.append(
        f'<text x="10" y="31" class="tick">blue: this check'
        f"{'; orange outline: predicted by cross-validation' if cv else ''}</text>"
    )
    for t in yt:
        parts.append(f'<line x1="{left}" x2="{width - right}" y1="{py(t):.1f}" y2="{py(t):.1f}" class="grid"/>')
        parts.append(f'<text x="{left - 6}" y="{py(t) + 4:.1f}" class="tick" text-anchor="end">{_fmt(t)}</text>')
    for t in edges_ticks:
        parts.append(
            f'<text x="{px(t):.1f}" y="{top + plot_h + 16:.1f}" class="tick" text-anchor="middle">{_fmt(t)}</text>'
        )
    for k, c in enumerate(counts):
        if c == 0:
            continue
        parts.append(
            f'<rect class="bin" x="{px(edges[k]):.1f}" y="{py(c):.1f}" width="{(edges[1] - edges[0]) * sx:.1f}" '
            f'height="{c * sy:.1f}" fill="#5b7fa6" stroke="#fff" stroke-width="0.5">'
            f"<title>{edges[k]:.3g}-{edges[k + 1]:.3g} px: {c} corners</title></rect>"
        )
    if cv_counts is not None:
        pts = [f"{px(0):.1f},{py(0):.1f}"]
        for k, c in enumerate(cv_counts):
            pts += [f"{px(edges[k]):.1f},{py(c):.1f}", f"{px(edges[k + 1]):.1f},{py(c):.1f}"]
        pts.append(f"{px(hi):.1f},{py(0):.1f}")
        parts.append(f'<polyline class="cv" points="{" ".join(pts)}" fill="none" stroke="{CV_CSS}" stroke-width="2"/>')
    for val, label, color in (
        (v.rms_px, f"RMS {v.rms_px:.2f}", "#222"),
        (v.max_rms_px, f"threshold {v.max_rms_px:g}", BAD_CSS),
    ):
        if val <= hi:
            parts.append(
                f'<line x1="{px(val):.1f}" x2="{px(val):.1f}" y1="{top}" y2="{top + plot_h}" stroke="{color}" '
                f'stroke-dasharray="5 3"/>'
            )
            near_right = px(val) > left + 0.75 * plot_w
            parts.append(
                f'<text x="{px(val) + (-4 if near_right else 4):.1f}" y="{top + 12 + (14 if color == BAD_CSS else 0)}" '
                f'class="tick" fill="{color}" text-anchor="{"end" if near_right else "start"}">{label}</text>'
            )
    parts.append(f'<line x1="{left}" x2="{left}" y1="{top}" y2="{top + plot_h}" class="axis"/>')
    parts.append(f'<line x1="{left}" x2="{width - right}" y1="{top + plot_h}" y2="{top + plot_h}" class="axis"/>')
    parts.append(
        f'<text x="{left + plot_w / 2:.1f}" y="{height - 6}" class="tick" text-anchor="middle">'
        "distance between detected and predicted corner (px)</text>"
    )
    parts.append("</svg>")
    return "".join(parts)


def _view_basis(azimuth_deg: float, elevation_deg: float) -> tuple[Array, Array, Array]:
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    toward_viewer = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    right = np.array([-math.sin(az), math.cos(az), 0.0])
    up = np.cross(toward_viewer, right)
    return right, up, toward_viewer


def svg_camera_poses(
    v: Verification,
    board: Board,
    azimuth_deg: float = -60.0,
    elevation_deg: float = 30.0,
    svg_id: str = "plot-poses",
    title: str = "Camera poses around the board",
    size: tuple[float, float] = (520.0, 420.0),
) -> str:
    """The camera of every image around the board, orthographic view, coloured by error.

    The camera poses are the measured ones (``inv(target2cam)`` from each image's own
    board fit). Drawn in the board frame turned so that "up" points out of the printed
    face (``(x, -y, -z)`` of the target frame); each camera is a small pyramid towards
    its image plane, labelled with its image number, linked to its overlay.
    """
    to_plot = np.diag([1.0, -1.0, -1.0])
    right, up, toward = _view_basis(azimuth_deg, elevation_deg)
    bw, bh = board.size_m
    cams = [invert_transform(c.measured_target2cam) for c in v.images]
    dists = [float(np.linalg.norm(c[:3, 3] - np.array([bw / 2, bh / 2, 0.0]))) for c in cams]
    frustum_depth = 0.15 * float(np.median(dists)) if dists else 0.05
    wpx, hpx = v.camera.image_size or (1280, 960)
    kinv = np.linalg.inv(v.camera.camera_matrix)
    corners_px = np.array([[0, 0, 1], [wpx, 0, 1], [wpx, hpx, 1], [0, hpx, 1]], dtype=float)
    rays = (kinv @ corners_px.T).T
    rays = rays / rays[:, 2:3] * frustum_depth  # points on a plane at frustum_depth in the camera frame

    def plot_pts(p_target: Array) -> Array:
        return np.asarray(p_target) @ to_plot.T

    shapes = []  # (depth, svg)
    frusta = []
    for c, cam2target in zip(v.images, cams):
        centre = cam2target[:3, 3]
        plane = (cam2target[:3, :3] @ rays.T).T + centre
        frusta.append((c, plot_pts(centre[None])[0], plot_pts(plane)))
    board_corners = plot_pts(np.array([[0, 0, 0], [bw, 0, 0], [bw, bh, 0], [0, bh, 0]], dtype=float))
    allpts = np.vstack([board_corners] + [np.vstack([f[1][None], f[2]]) for f in frusta]) if frusta else board_corners
    sx_all, sy_all = allpts @ right, -(allpts @ up)
    width, height = size
    margin, top_pad = 30.0, 24.0
    scale = min(
        (width - 2 * margin) / max(float(sx_all.max() - sx_all.min()), 1e-6),
        (height - 2 * margin - top_pad) / max(float(sy_all.max() - sy_all.min()), 1e-6),
    )
    ox = width / 2 - scale * float(sx_all.max() + sx_all.min()) / 2
    oy = (height + top_pad) / 2 - scale * float(sy_all.max() + sy_all.min()) / 2

    def scr(p: Array) -> tuple[float, float]:
        return ox + scale * float(p @ right), oy - scale * float(p @ up)

    def poly(points: Array) -> str:
        return " ".join(f"{x:.1f},{y:.1f}" for x, y in (scr(p) for p in points))

    # Board: squares as a light checker, then its axes.
    nx = board.squares_x if isinstance(board, CharucoBoard) else board.inner_corners_x + 1
    ny = board.squares_y if isinstance(board, CharucoBoard) else board.inner_corners_y + 1
    sq = board.square_length
    board_svg = [
        f'<polygon class="board" points="{poly(board_corners)}" fill="#f4f4f4" stroke="#555" stroke-width="1"/>'
    ]
    for i in range(nx):
        for j in range(ny):
            if (i + j) % 2 == 0:
                cell = plot_pts(
                    np.array(
                        [
                            [i * sq, j * sq, 0],
                            [(i + 1) * sq, j * sq, 0],
                            [(i + 1) * sq, (j + 1) * sq, 0],
                            [i * sq, (j + 1) * sq, 0],
                        ],
                        dtype=float,
                    )
                )
                board_svg.append(f'<polygon points="{poly(cell)}" fill="#c8c8c8"/>')
    axis_len = 3 * sq
    colours = ("#d62728", "#2ca02c", "#1f77b4")
    for k, (label, vec) in enumerate((("x", [axis_len, 0, 0]), ("y", [0, axis_len, 0]), ("z", [0, 0, axis_len]))):
        a, b = scr(plot_pts(np.zeros(3)[None])[0]), scr(plot_pts(np.array(vec, dtype=float)[None])[0])
        board_svg.append(
            f'<line x1="{a[0]:.1f}" y1="{a[1]:.1f}" x2="{b[0]:.1f}" y2="{b[1]:.1f}" stroke="{colours[k]}" '
            'stroke-width="2.5"/>'
        )
        board_svg.append(f'<text x="{b[0] + 3:.1f}" y="{b[1] - 3:.1f}" class="tick" fill="{colours[k]}">{label}</text>')
    board_depth = float(np.mean(board_corners @ toward))
    shapes.append((board_depth, "".join(board_svg)))
    for idx, (c, centre, plane) in enumerate(frusta):
        ok = c.rms_px <= v.max_rms_px
        colour = GOOD_CSS if ok else BAD_CSS
        lines = "".join(
            f'<line x1="{scr(centre)[0]:.1f}" y1="{scr(centre)[1]:.1f}" x2="{scr(p)[0]:.1f}" y2="{scr(p)[1]:.1f}"/>'
            for p in plane
        )
        cx, cy = scr(centre)
        number = idx + 1
        # The optical axis down to where it meets the board plane.
        cam2target = cams[idx]
        axis, origin = cam2target[:3, 2], cam2target[:3, 3]
        if abs(axis[2]) > 1e-9 and -origin[2] / axis[2] > 0:
            hit = scr(plot_pts((origin - origin[2] / axis[2] * axis)[None])[0])
            lines += (
                f'<line class="sight" x1="{cx:.1f}" y1="{cy:.1f}" x2="{hit[0]:.1f}" y2="{hit[1]:.1f}" '
                'stroke-opacity="0.35" stroke-dasharray="3 3"/>'
            )
        tip = f"{c.name}: camera {np.linalg.norm(centre) * 1000:.0f} mm from the board origin, RMS {c.rms_px:.3f} px"
        shapes.append(
            (
                float(centre @ toward),
                f'<a href="#{_anchor(c.name)}"><g class="camera" stroke="{colour}" stroke-width="1.2">'
                f"<title>{_esc(tip)}</title>"
                f'<polygon points="{poly(plane)}" fill="{colour}" fill-opacity="0.25"/>{lines}'
                f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="2.5" fill="{colour}"/>'
                f'<text x="{cx + 4:.1f}" y="{cy - 4:.1f}" class="tick" stroke="none" fill="#222">{number}</text>'
                "</g></a>",
            )
        )
    shapes.sort(key=lambda s: s[0])
    parts = [
        f'<svg id="{svg_id}" class="plot" xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" '
        f'height="{height:.0f}" viewBox="0 0 {width:.0f} {height:.0f}" role="img" aria-label="{_esc(title)}">',
        f'<text x="10" y="16" class="title">{_esc(title)}</text>',
    ]
    parts += [s for _, s in shapes]
    parts.append("</svg>")
    return "".join(parts)


# ------------------------------------------------------------------ HTML


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 24px; color: #222;
       max-width: 1400px; }
h1 { font-size: 22px; margin: 0 0 8px 0; } h2 { font-size: 18px; margin-top: 28px; border-bottom: 1px solid #ddd; }
.verdict { padding: 10px 14px; border-radius: 6px; color: #fff; font-weight: 600; margin: 10px 0 14px 0; }
.verdict.pass { background: #2e8b57; } .verdict.fail { background: #c0392b; }
table { border-collapse: collapse; font-size: 13px; }
td, th { padding: 3px 9px; border-bottom: 1px solid #eee; text-align: right; }
th { background: #f6f6f6; } td.name, th.name { text-align: left; } tr.bad td { background: #fbe4e1; }
table.summary td:first-child { text-align: left; color: #555; } table.summary td { text-align: left; }
.plots { display: flex; flex-wrap: wrap; gap: 18px; align-items: flex-start; }
svg.plot { background: #fff; border: 1px solid #e3e3e3; border-radius: 4px; }
svg .title { font-size: 13px; font-weight: 600; fill: #333; } svg .tick { font-size: 11px; fill: #444; }
svg .grid { stroke: #eee; } svg .axis { stroke: #888; }
.overlays { display: grid; grid-template-columns: repeat(auto-fill, minmax(460px, 1fr)); gap: 14px; }
figure { margin: 0; } figure img { width: 100%; height: auto; border: 1px solid #ccc; }
figure.bad figcaption { color: #c0392b; font-weight: 600; } figcaption { font-size: 13px; padding: 2px 0; }
.notes li { margin: 4px 0; } .muted { color: #777; font-size: 12px; }
"""


def _jpeg_data_uri(img: NDArray[np.uint8], max_width: int = 1024, quality: int = 85) -> str:
    h, w = img.shape[:2]
    if w > max_width:
        img = cv2.resize(img, (max_width, int(round(h * max_width / w))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover
        raise RuntimeError("cannot encode an overlay as JPEG")
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def _f(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "-"


def render_html(sv: SessionVerification, overlays: dict[str, NDArray[np.uint8]] | None = None) -> str:
    """The self-contained HTML report (plots as inline SVG, overlays as base64 JPEG)."""
    v = sv.verification
    res = v.result
    imgs = overlays if overlays is not None else overlay_images(sv)
    cv = v.cross_validation
    t_mm = res.transform[:3, 3] * 1000.0
    rows = [
        ("result", f"{_esc(str(res.path))} ({res.setup}, {res.method or 'method not stated'})"),
        ("session", f"{_esc(str(sv.images_dir))}, poses {_esc(str(sv.robot_poses))}"),
        (res.transform_name, f"translation {t_mm[0]:.2f}, {t_mm[1]:.2f}, {t_mm[2]:.2f} mm"),
        ("intrinsics", "from the result" if v.camera_source == "result" else _esc(v.camera_source)),
        (
            "images",
            f"{len(v.images)} checked, {len(v.skipped)} skipped"
            + (" (the images the result was solved from)" if v.same_images_as_solve else ""),
        ),
        (
            "reprojection",
            f"RMS <b>{v.rms_px:.3f} px</b>, max {v.max_px:.3f} px, median image {v.median_image_rms_px:.3f} px; "
            f"{_f(v.rms_mm)} mm on the board; the images' own board fits: {v.pnp_rms_px:.3f} px",
        ),
        (
            "board pose per image",
            f"{v.consistency_translation_mm:.3f} mm, {v.consistency_rotation_deg:.4f} deg RMS from "
            f"the result's {res.target_name}",
        ),
        (
            "AX = XB",
            f"{_f(v.motion_translation_mm)} mm, {_f(v.motion_rotation_deg, 4)} deg RMS over {v.motions} motions",
        ),
        (
            "board pose of this session",
            f"{v.target_offset_translation_mm:.3f} mm, {v.target_offset_rotation_deg:.4f} deg "
            f"from the result's; with it the RMS is {v.refit_target_rms_px:.3f} px",
        ),
    ]
    if cv is not None:
        kind = "leave-one-out" if cv.leave_one_out else f"{cv.folds}-fold"
        rows.append(
            (
                "cross-validation",
                f"{kind}, re-solved on this session's images independently of the result: "
                f"predicted RMS <b>{cv.rms_px:.3f} px</b> (max {cv.max_px:.3f} px, "
                f"{_f(cv.rms_mm)} mm on the board) against {cv.in_sample_rms_px:.3f} px in-sample; "
                f"the answer moves by {cv.spread_translation_mm:.3f} mm, "
                f"{cv.spread_rotation_deg:.4f} deg RMS between folds",
            )
        )
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>handeye verify: {_esc(res.path.name)} ({v.verdict})</title>",
        f"<style>{_CSS}</style></head><body>",
    ]
    out.append(f"<h1>handeye verify: {_esc(res.path.name)}</h1>")
    out.append(f'<div id="verdict" class="verdict {v.verdict}">{_esc(v.verdict_line)}</div>')
    out.append(
        '<table class="summary" id="summary">'
        + "".join(f"<tr><td>{k}</td><td>{val}</td></tr>" for k, val in rows)
        + "</table>"
    )
    if v.notes:
        out.append('<ul class="notes" id="notes">' + "".join(f"<li>{_esc(n)}</li>" for n in v.notes) + "</ul>")
    out.append("<h2>Plots</h2>")
    out.append(
        '<p class="muted">Click a bar or a camera to jump to its image. Green: within the threshold; red: above it.</p>'
    )
    out.append('<div class="plots">' + svg_error_bars(v) + svg_error_histogram(v) + "</div>")
    out.append(
        '<div class="plots">'
        + svg_camera_poses(v, sv.board)
        + svg_camera_poses(
            v,
            sv.board,
            azimuth_deg=-90.0,
            elevation_deg=90.0,
            svg_id="plot-poses-top",
            title="Seen from in front of the board",
        )
        + "</div>"
    )
    out.append("<h2>Images</h2>")
    head = [
        "#",
        "image",
        "corners",
        "RMS px",
        "max px",
        "mm on board",
        "board pose mm",
        "board pose deg",
        "AX=XB mm",
        "AX=XB deg",
        "own fit px",
    ]
    cv_rms = {p.name: p for p in cv.predicted} if cv else {}
    if cv:
        head.append("CV RMS px")
    out.append(
        '<table id="per-image"><tr>'
        + "".join(f'<th class="{"name" if h == "image" else ""}">{h}</th>' for h in head)
        + "</tr>"
    )
    for k, c in enumerate(v.images):
        cls = "" if c.rms_px <= v.max_rms_px else ' class="bad"'
        cells = [
            str(k + 1),
            f'<a href="#{_anchor(c.name)}">{_esc(c.name)}</a>',
            str(c.corners),
            _f(c.rms_px),
            _f(c.max_px),
            _f(c.rms_mm),
            _f(c.target_translation_mm),
            _f(c.target_rotation_deg, 4),
            _f(c.motion_translation_mm),
            _f(c.motion_rotation_deg, 4),
            _f(c.pnp_rms_px),
        ]
        if cv:
            cells.append(_f(cv_rms[c.name].rms_px) if c.name in cv_rms else "-")
        out.append(
            f"<tr{cls}>"
            + "".join(f'<td class="{"name" if i == 1 else ""}">{cell}</td>' for i, cell in enumerate(cells))
            + "</tr>"
        )
    out.append("</table>")
    if v.skipped:
        out.append(
            '<h2>Skipped</h2><ul id="skipped">'
            + "".join(f"<li>{_esc(n)}: {_esc(r)}</li>" for n, r in v.skipped.items())
            + "</ul>"
        )
    out.append(
        '<h2>Overlays</h2><p class="muted">Green circles: detected corners. Red crosses: corners predicted '
        "through robot pose, hand-eye transform, board pose and intrinsics. Yellow: error vectors, magnified "
        "(factor in each image). Arrows: board axes x, y, z where the result puts the board.</p>"
    )
    out.append('<div class="overlays" id="overlays">')
    for k, c in enumerate(v.images):
        if c.name not in imgs:
            continue
        cls = "" if c.rms_px <= v.max_rms_px else ' class="bad"'
        out.append(
            f'<figure id="{_anchor(c.name)}"{cls}><img alt="{_esc(c.name)} overlay" '
            f'src="{_jpeg_data_uri(imgs[c.name])}"><figcaption>{k + 1}. {_esc(c.name)}: '
            f"RMS {c.rms_px:.3f} px, max {c.max_px:.3f} px</figcaption></figure>"
        )
    out.append("</div>")
    out.append(
        f'<p class="muted">Written by handeye {__version__}. Machine-readable figures: handeye verify -o report.yaml '
        "(keys in docs/verify.md).</p></body></html>"
    )
    return "\n".join(out)


def write_html_report(
    path: str | os.PathLike[str], sv: SessionVerification, overlays: dict[str, NDArray[np.uint8]] | None = None
) -> None:
    """Write the HTML report atomically."""
    atomic_write_text(path, render_html(sv, overlays))
