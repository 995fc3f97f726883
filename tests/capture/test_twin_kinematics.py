"""The digital twin of an arm with a wrong model: the camera sees the board from the true kinematics.

The controller emulator (a separate process, driven by ur_rtde's own control and receive
clients) moves its nominal UR5e and reports ``actual_TCP_pose`` from the nominal DH; the rig
file carries the arm's true kinematics (``robot_model_true``: the UR5e plus DH deltas), so
the simulated camera reads ``actual_q`` and renders from the true forward kinematics. A
planned capture then writes a session whose robot.csv pose columns are the nominal FK of
its joint columns while its images show the board where the true FK puts it.

End to end (issue 30): a 32-station plan captured on the twin of an arm whose DH is off, solved
from the pose columns and with ``--robot-model ur5e`` (the default ``--kinematics auto``): the
model choice takes the DH correction and the error drops; on the twin of an exact arm it takes
none and the answer is the pose columns' one.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from handeye_cli.core.geometry import transform_difference, transform_from_pose_rotvec
from handeye_cli.core.kinematics import (
    PRESETS,
    PerturbedArm,
    dh_delta_in_model_frames,
    dh_identifiability,
    dh_parameter_label,
)
from handeye_cli.io.poses import CAPTURE_JOINT_COLUMNS, POSE_COLUMNS
from handeye_cli.io.rig_file import load_rig
from handeye_cli.io.robot_model import perturbed_arm_block
from tests.capture.session_files import csv_rows
from tests.capture.test_planned import SETTLE_S, TIME_SCALE, Twin, beyond_the_plans_limits, make_plan, run
from tests.pipeline.test_kinematic_correction import _dh_frame, _dh_table
from tests.pipeline.test_simulate_joints import reprojection_rms_px
from tests.support.emulator_process import free_loopback_host, running_emulator

pytest.importorskip("rtde_control")
pytestmark = pytest.mark.slow

STATIONS = 5


def test_a_twin_capture_sees_the_true_arm_and_records_the_nominal_poses(tmp_path):
    (tmp_path / "twin").mkdir()
    twin = Twin(tmp_path / "twin")
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(30))
    rig_file = twin.folder / "rig.yaml"
    data = yaml.safe_load(rig_file.read_text())
    rig_file.write_text(yaml.safe_dump({**data, "robot_model_true": perturbed_arm_block(arm)}))
    rig = load_rig(rig_file)
    assert rig.arm is not None
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE):
        make_plan(twin, host, tmp_path / "plan.yaml", stations=STATIONS)
        res = run("capture-plan", tmp_path / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--settle", SETTLE_S)
    assert res.exit_code == 0, res.output + res.stderr
    rows = csv_rows(session)
    assert len(rows) == STATIONS
    rms_px = []
    for row in rows:
        q = np.array([float(row[c]) for c in CAPTURE_JOINT_COLUMNS])
        recorded = transform_from_pose_rotvec([float(row[c]) for c in POSE_COLUMNS])
        # the pose columns: the controller's nominal UR5e forward kinematics of actual_q
        np.testing.assert_allclose(recorded, PRESETS["ur5e"].tcp2base(q), rtol=0, atol=1e-9)
        image = cv2.imread(str(session / "images" / row["image"]), cv2.IMREAD_GRAYSCALE)
        at_true = reprojection_rms_px(image, rig.board, rig.camera, rig.target2cam(arm.true.tcp2base(q)))
        at_nominal = reprojection_rms_px(image, rig.board, rig.camera, rig.target2cam(recorded))
        rms_px.append((at_true, at_nominal))
    # the images: rendered 960x720 corners from the true chain of the recorded joint angles, measured
    # 0.04-0.10 px; from the nominal poses (off by the model's error, mm and tenths of a degree at the
    # TCP) 1.2-2.1 px
    assert all(at_true < 0.15 and at_nominal > 5 * at_true for at_true, at_nominal in rms_px), rms_px
    assert max(at_nominal for _, at_nominal in rms_px) > 1.0, rms_px


# ------------------------------------------------------------------ the twin test end to end (issue 30)

#: Stations of the planned capture the corrections are solved from (the issue: 30-40).
PLANNED_STATIONS = 32
#: The images of the end-to-end twin: 640x480, as the offline model-choice twin's.
PLANNED_IMAGE_SIZE = (640, 480)


@dataclass(frozen=True)
class PlannedCapture:
    """A planned capture on the emulator twin: the twin's files, the plan, the session, what the arm received."""

    twin: Twin
    arm: PerturbedArm
    plan: dict
    session: Path
    journal: list[dict]


def _planned_capture(folder: Path, arm: PerturbedArm) -> PlannedCapture:
    """Plan PLANNED_STATIONS stations and capture them through ur_rtde on the emulator twin of ``arm``.

    The emulator moves and reports the nominal UR5e; the rig's ``robot_model_true`` is ``arm``, so
    the simulated camera renders each image from the true forward kinematics of ``actual_q``.
    """
    (folder / "twin").mkdir(parents=True)
    twin = Twin(folder / "twin", image_size=PLANNED_IMAGE_SIZE)
    rig_file = twin.folder / "rig.yaml"
    rig_file.write_text(yaml.safe_dump({**yaml.safe_load(rig_file.read_text()),
                                        "robot_model_true": perturbed_arm_block(arm)}))
    host = free_loopback_host()
    session = folder / "session"
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        # the controller checks the stations (safety limits, flips): the refused ones are replaced
        plan = make_plan(twin, host, folder / "plan.yaml", PLANNED_STATIONS, "--check-on-robot")
        before = len(emulator.commands())  # what plan itself asked the controller
        res = run("capture-plan", folder / "plan.yaml", "--robot", host, "--camera", twin.camera,
                  "--out", session, "--execute", "--yes", "--settle", SETTLE_S)
        journal = emulator.commands()[before:]
    assert res.exit_code == 0, res.output + res.stderr
    assert f"stopped: plan done; {PLANNED_STATIONS} samples" in res.output
    shutil.copy(twin.folder / "camera.yaml", session / "camera.yaml")
    return PlannedCapture(twin, arm, plan, session, journal)


def _assert_the_arm_went_through_the_plan(capture: PlannedCapture) -> None:
    """What the emulator received: one moveJ per station, in the plan's order, to the plan's pose (its FK)."""
    moves = [e for e in capture.journal if e["command"] == "moveJ"]
    stations = [s["tcp_pose"] for s in capture.plan["stations"]]
    assert len(stations) == PLANNED_STATIONS and len(moves) == PLANNED_STATIONS
    assert all(e["program_running"] for e in moves)
    for move, pose in zip(moves, stations, strict=True):
        dt, dr = transform_difference(PRESETS["ur5e"].tcp2base(move["q"]), transform_from_pose_rotvec(pose))
        assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    assert beyond_the_plans_limits(capture.journal, capture.plan) == []
    rows = csv_rows(capture.session)
    assert len(rows) == PLANNED_STATIONS
    for row, move in zip(rows, moves, strict=True):  # each sample taken where the arm was sent
        q = np.array([float(row[c]) for c in CAPTURE_JOINT_COLUMNS])
        assert np.abs(q - np.array(move["q"])).max() < 1e-6


def _solve(session: Path, name: str, *args: object) -> dict:
    """``handeye solve SESSION ARGS -o NAME`` through the CLI; the result file's mapping."""
    res = run("solve", session, "--jobs", "1", "-o", session / name, *args)
    assert res.exit_code == 0, res.output + res.stderr
    return yaml.safe_load((session / name).read_text())


@pytest.fixture(scope="module")
def perturbed_capture(tmp_path_factory) -> PlannedCapture:
    """The twin of a UR5e whose true DH is off: joint offsets 0.05-0.1 deg, d and a 0.2-0.5 mm."""
    return _planned_capture(tmp_path_factory.mktemp("perturbed"), PerturbedArm.drawn("ur5e", np.random.default_rng(30)))


@pytest.fixture(scope="module")
def exact_capture(tmp_path_factory) -> PlannedCapture:
    return _planned_capture(tmp_path_factory.mktemp("exact"), PerturbedArm.exact("ur5e"))


def test_a_planned_capture_of_a_wrong_model_chooses_the_dh_correction_and_the_error_drops(perturbed_capture):
    capture = perturbed_capture
    _assert_the_arm_went_through_the_plan(capture)
    plain = _solve(capture.session, "plain.yaml")
    auto = _solve(capture.session, "auto.yaml", "--robot-model", "ur5e")
    arm, truth = capture.arm, capture.twin.cam2hand
    frame = _dh_frame("eye-in-hand", truth, arm)
    raw_t, raw_r = transform_difference(np.array(plain["transform"]["matrix"]), truth)
    plain_t, plain_r = transform_difference(np.array(plain["transform"]["matrix"]), frame)
    fixed_t, fixed_r = transform_difference(np.array(auto["transform"]["matrix"]), frame)
    block = auto["model_choice"]["kinematics"]
    held = block["held_out_rms_px"]
    converged, _, _ = dh_delta_in_model_frames(arm.nominal, arm.delta, dh_identifiability(arm.nominal))
    print(f"\n{PLANNED_STATIONS} planned stations; without correction: {plain_t * 1000:.3f} mm "
          f"{np.degrees(plain_r):.4f} deg in the corrected frames (against the raw truth {raw_t * 1000:.3f} mm "
          f"{np.degrees(raw_r):.4f} deg)")
    print(f"auto chose {block['chosen']}: {fixed_t * 1000:.3f} mm {np.degrees(fixed_r):.4f} deg")
    print(f"held-out RMS (px): {held}")
    print("\n".join(_dh_table(auto["refinement"], converged)))
    assert block["chosen"] == "dh" and auto["refinement"]["kinematics"] == "dh"
    assert fixed_t * 3 <= plain_t and fixed_r * 3 <= plain_r
    assert held["dh"] < held["none"]
    # the link errors come back: the 7 lengths the data tell apart (d_2, d_5, a_1-a_5), each within 3 of its
    # stated sigmas of the value it converges to (measured on this capture: 0.1-1.2 sigmas, 0.004-0.12 mm)
    info = auto["refinement"]
    lengths = [k for k in range(6, 18) if f"dh_{dh_parameter_label(k)}_mm" in info]
    assert len(lengths) == 7, [dh_parameter_label(k) for k in lengths]
    for k in lengths:
        label = dh_parameter_label(k)
        off_mm = abs(float(info[f"dh_{label}_mm"]) - converged[k] * 1000)
        assert off_mm <= max(3 * float(info[f"dh_{label}_sigma_mm"]), 0.02), (label, off_mm)


def test_a_planned_capture_of_an_exact_model_keeps_no_correction_and_the_pose_column_answer(exact_capture):
    capture = exact_capture
    _assert_the_arm_went_through_the_plan(capture)
    plain = _solve(capture.session, "plain.yaml")
    auto = _solve(capture.session, "auto.yaml", "--robot-model", "ur5e")
    block = auto["model_choice"]["kinematics"]
    truth = capture.twin.cam2hand
    plain_x, auto_x = np.array(plain["transform"]["matrix"]), np.array(auto["transform"]["matrix"])
    plain_t, plain_r = transform_difference(plain_x, truth)
    moved_t, moved_r = transform_difference(auto_x, plain_x)
    print(f"\nexact arm, {PLANNED_STATIONS} planned stations: auto chose {block['chosen']}; pose columns "
          f"{plain_t * 1000:.4f} mm {np.degrees(plain_r):.5f} deg from the truth; auto moved it "
          f"{moved_t * 1000:.2e} mm {np.degrees(moved_r):.2e} deg; held-out RMS (px): {block['held_out_rms_px']}")
    assert block["chosen"] == "none" and auto["refinement"]["kinematics"] == "none"
    np.testing.assert_allclose(auto_x, plain_x, rtol=0, atol=1e-9)
