"""``report.yaml`` of ``handeye verify -o``: the keys are those docs/verify.md lists, the file reads back."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.io.result_file import write_result
from handeye_cli.pipeline.solve import solve_session
from handeye_cli.pipeline.verify import SessionVerification, verify_session
from handeye_cli.report.verify_report import FORMAT_NAME, FORMAT_VERSION, HEADER, report_mapping, write_report_yaml

#: verifies a rendered session with cross-validation: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow

DOCS = Path(__file__).resolve().parents[2] / "docs" / "verify.md"


@pytest.fixture(scope="module")
def verified(tmp_path_factory, eye_in_hand_session) -> SessionVerification:
    s = eye_in_hand_session
    result = solve_session(
        s / "images",
        read_robot_csv(s / "robot.csv"),
        load_board(s / "board.yaml"),
        load_camera(s / "camera.yaml"),
        "eye-in-hand",
        jobs=2,
    )
    path = tmp_path_factory.mktemp("solved") / "handeye.yaml"
    write_result(path, result)
    return verify_session(path, s, cv_folds=5, jobs=2)


def documented_keys() -> set[str]:
    """Dotted key paths in the first column of the key table of docs/verify.md (``<image>`` for an image name).

    A row may list siblings after a full path: ``cross_validation.rms_px``, ``max_px``.
    """
    text = DOCS.read_text(encoding="utf-8")
    section = text.split("## `report.yaml` keys", 1)[1].split("\n## ", 1)[0]
    keys = set()
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        first = line.split("|")[1]
        names = re.findall(r"`([^`]+)`", first)
        prefix = names[0].rpartition(".")[0]
        for name in names:
            keys.add(name if "." in name or not prefix else f"{prefix}.{name}")
    return keys


def written_keys(mapping: dict, documented: set[str], prefix: str = "") -> set[str]:
    """Dotted key paths of ``mapping``, down to the documented ones and to per-image blocks."""
    out = set()
    for key, value in mapping.items():
        path = f"{prefix}{key}"
        if path in documented or not isinstance(value, dict):
            out.add(path)
        elif key == "per_image":
            out.add(f"{path}.<image>")
        else:
            out |= written_keys(value, documented, path + ".")
    return out


def test_every_key_is_documented_and_every_documented_key_written(verified):
    documented = documented_keys()
    assert "reprojection.per_image.<image>" in documented and "cross_validation.max_px" in documented
    with_cv = written_keys(report_mapping(verified), documented)
    assert with_cv == documented
    no_cv = replace(verified, verification=replace(verified.verification, cross_validation=None))
    written = written_keys(report_mapping(no_cv), documented)
    assert written == {k for k in documented if not k.startswith("cross_validation.")}


def test_report_file_reads_back_as_its_mapping(tmp_path, verified):
    path = tmp_path / "report.yaml"
    write_report_yaml(path, verified)
    text = path.read_text(encoding="utf-8")
    assert text.startswith(HEADER)
    data = yaml.safe_load(text)
    assert data == report_mapping(verified)
    assert data["format"] == FORMAT_NAME == "handeye-verify" and data["format_version"] == FORMAT_VERSION == 1
    v = verified.verification
    assert data["reprojection"]["rms_px"] == pytest.approx(v.rms_px, abs=1e-6)
    assert list(data["reprojection"]["worst_images"]) == [c.name for c in v.worst_images(3)]
    folds = [b["fold"] for b in data["cross_validation"]["per_image"].values()]
    assert folds == [f + 1 for f in v.cross_validation.fold_of]  # 1-based in the file
    assert data["verdict"] == "pass" and data["verdict_line"] == v.verdict_line


def test_figures_that_cannot_be_computed_are_null(verified):
    v = verified.verification
    images = [replace(c, motion_translation_mm=math.nan, motion_rotation_deg=math.nan) for c in v.images]
    v = replace(v, images=images, motion_translation_mm=math.nan, motion_rotation_deg=math.nan)
    data = report_mapping(replace(verified, verification=v))
    assert data["ax_xb"]["translation_mm"] is None and data["ax_xb"]["rotation_deg"] is None
    assert all(b == {"translation_mm": None, "rotation_deg": None} for b in data["ax_xb"]["per_image"].values())
