"""The verify report (``handeye verify -o report.yaml``); every key is in docs/verify.md.

This module is the one owner of the format: its name and version, its keys and the
figure each key holds. The figures come from :mod:`handeye_cli.pipeline.verify`, a
layer above this one, so the report is built from what the protocols below describe
(the attributes it reads) rather than from the pipeline's classes: any object with
those attributes will do, and ``pipeline.verify.SessionVerification`` has them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from handeye_cli._version import __version__
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.io.result_file import LoadedResult, transform_block
from handeye_cli.io.yamlio import write_yaml

FORMAT_NAME = "handeye-verify"
FORMAT_VERSION = 1

HEADER = "# handeye verify report. Keys: docs/verify.md. Pixels (px), millimetres (mm), degrees (deg).\n"


# ------------------------------------------------------------------ what the report reads
# Read-only properties so that frozen dataclasses (``pipeline.verify``) match them.


class CheckedImage(Protocol):
    """The figures of one image (``pipeline.verify.ImageCheck``)."""

    @property
    def name(self) -> str: ...
    @property
    def corners(self) -> int: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def max_px(self) -> float: ...
    @property
    def rms_mm(self) -> float: ...
    @property
    def pnp_rms_px(self) -> float: ...
    @property
    def target_translation_mm(self) -> float: ...
    @property
    def target_rotation_deg(self) -> float: ...
    @property
    def motion_translation_mm(self) -> float: ...
    @property
    def motion_rotation_deg(self) -> float: ...


class CrossValidated(Protocol):
    """K-fold cross-validation figures (``pipeline.verify.CrossValidation``)."""

    @property
    def folds(self) -> int: ...
    @property
    def leave_one_out(self) -> bool: ...
    @property
    def fold_of(self) -> Sequence[int]: ...
    @property
    def predicted(self) -> Sequence[CheckedImage]: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def max_px(self) -> float: ...
    @property
    def rms_mm(self) -> float: ...
    @property
    def in_sample_rms_px(self) -> float: ...
    @property
    def spread_translation_mm(self) -> float: ...
    @property
    def spread_rotation_deg(self) -> float: ...


class VerificationFigures(Protocol):
    """Everything measured on the session (``pipeline.verify.Verification``)."""

    @property
    def result(self) -> LoadedResult: ...
    @property
    def camera(self) -> CameraIntrinsics: ...
    @property
    def camera_source(self) -> str: ...
    @property
    def images(self) -> Sequence[CheckedImage]: ...
    @property
    def skipped(self) -> Mapping[str, str]: ...
    @property
    def same_images_as_solve(self) -> bool: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def max_px(self) -> float: ...
    @property
    def median_image_rms_px(self) -> float: ...
    @property
    def rms_mm(self) -> float: ...
    @property
    def pnp_rms_px(self) -> float: ...
    @property
    def refit_target_rms_px(self) -> float: ...
    @property
    def consistency_translation_mm(self) -> float: ...
    @property
    def consistency_rotation_deg(self) -> float: ...
    @property
    def target_offset_translation_mm(self) -> float: ...
    @property
    def target_offset_rotation_deg(self) -> float: ...
    @property
    def session_target(self) -> np.ndarray: ...
    @property
    def motions(self) -> int: ...
    @property
    def motion_translation_mm(self) -> float: ...
    @property
    def motion_rotation_deg(self) -> float: ...
    @property
    def cross_validation(self) -> CrossValidated | None: ...
    @property
    def max_rms_px(self) -> float: ...
    @property
    def threshold_given(self) -> bool: ...
    @property
    def verdict(self) -> str: ...
    @property
    def verdict_line(self) -> str: ...
    @property
    def notes(self) -> Sequence[str]: ...
    def worst_images(self, count: int = 3) -> Sequence[CheckedImage]: ...


class VerifiedSession(Protocol):
    """A verification and the session it was run on (``pipeline.verify.SessionVerification``)."""

    @property
    def verification(self) -> VerificationFigures: ...
    @property
    def images_dir(self) -> Path: ...
    @property
    def robot_poses(self) -> Path: ...


# ------------------------------------------------------------------ the mapping


def _num(value: float | None, digits: int = 6) -> float | None:
    """A float for YAML, rounded; None for NaN."""
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


def report_mapping(sv: VerifiedSession) -> dict[str, Any]:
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
                for p, f in zip(cv.predicted, cv.fold_of, strict=True)
            },
        }
    out["threshold"] = {"max_rms_px": v.max_rms_px, "given": v.threshold_given}
    out["verdict"] = v.verdict
    out["verdict_line"] = v.verdict_line
    out["notes"] = list(v.notes)
    return out


def write_report_yaml(path: str | os.PathLike[str], sv: VerifiedSession) -> None:
    """Write ``report.yaml`` atomically (temporary name, then rename)."""
    write_yaml(path, report_mapping(sv), header=HEADER)
