"""``kinematics="auto"``: the model choice decides by held-out prediction whether the robot model's
joint-offset correction is used (issue 30; pipeline/model_choice.py: choose_kinematics).

Twin sessions of a UR5e (pipeline/simulate_joints.py), small (20 views, 640x480): the camera sees the
board from the true kinematics, the poses are the nominal model's. An arm whose joint zero offsets are
off must get the correction (and the error drop it brings); an exact arm must keep no correction and
the very answer of ``kinematics=None``, eye-in-hand and eye-to-hand (where the correction made an exact
model 2-3 times worse: benchmarks/RESULTS.md). The approximate comparison (one Gauss-Newton step per
fold) must pick what solved folds pick.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import transform_difference
from handeye_cli.core.kinematics import PerturbedArm
from handeye_cli.core.model import CalibrationResult, Observations
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.io.result_file import load_result_mapping, write_result
from handeye_cli.pipeline import model_choice, solve
from handeye_cli.pipeline.closed_form import closed_form
from handeye_cli.pipeline.joint_poses import read_joint_samples
from handeye_cli.pipeline.observe import DetectionPass, gather_observations
from handeye_cli.pipeline.simulate_joints import JointSessionOptions, simulate_joint_session
from handeye_cli.pipeline.solve import SolveOptions, solve_observations, transform_in_model_frames

VIEWS = 20
SIZE = (640, 480)


@dataclass(frozen=True)
class Twin:
    """A rendered twin session: its observations, joint angles by image, the truth in the model's frames."""

    setup: str
    arm: PerturbedArm
    obs: Observations
    joints: dict[str, np.ndarray]
    truth_in_model_frames: np.ndarray

    def options(self, kinematics: str | None) -> SolveOptions:
        return SolveOptions(kinematics=kinematics, robot_model=self.arm.nominal, joint_angles_rad=self.joints)

    def error(self, result: CalibrationResult) -> tuple[float, float]:
        """(mm, deg) of the answer from the truth (in the frames of the controller's joint angles)."""
        dt, dr = transform_difference(result.transform, self.truth_in_model_frames)
        return dt * 1000.0, float(np.degrees(dr))


def _twin(folder: Path, setup: str, arm: PerturbedArm) -> Twin:
    simulate_joint_session(folder, JointSessionOptions(setup=setup, n_poses=VIEWS, seed=1000, image_size=SIZE), arm,
                           jobs=2)
    obs = gather_observations(folder / "images", read_robot_csv(folder / "robot.csv"),
                              load_board(folder / "board.yaml"), load_camera(folder / "camera.yaml"), setup,
                              DetectionPass(jobs=2))
    samples = read_joint_samples(folder / "robot.csv")
    assert samples.image_names is not None
    truth = np.array(yaml.safe_load((folder / "ground_truth.yaml").read_text())["transform"]["matrix"])
    offsets = arm.delta.theta_rad
    frame = transform_in_model_frames(setup, arm.nominal, truth, float(offsets[0]), float(offsets[-1]))
    return Twin(setup, arm, obs, dict(zip(samples.image_names, samples.q_rad)), frame)


@pytest.fixture(scope="module")
def offsets_twin(tmp_path_factory):
    """Eye-in-hand, joint zero offsets 0.05-0.1 deg off, no link errors (what the correction models)."""
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(0), link_error_mm=(0.0, 0.0))
    return _twin(tmp_path_factory.mktemp("offsets") / "session", "eye-in-hand", arm)


@pytest.fixture(scope="module")
def exact_twin(tmp_path_factory):
    return _twin(tmp_path_factory.mktemp("exact") / "session", "eye-in-hand", PerturbedArm.exact("ur5e"))


@pytest.fixture(scope="module")
def exact_eye_to_hand_twin(tmp_path_factory):
    return _twin(tmp_path_factory.mktemp("exact_eth") / "session", "eye-to-hand", PerturbedArm.exact("ur5e"))


def _note(result: CalibrationResult) -> str:
    return next(n for n in result.notes if n.startswith("kinematic correction chosen by held-out prediction"))


@pytest.mark.slow
def test_a_wrong_joint_offset_model_chooses_the_correction_and_the_error_drops(offsets_twin):
    plain = solve_observations(offsets_twin.obs, offsets_twin.options(None))
    auto = solve_observations(offsets_twin.obs, offsets_twin.options("auto"))
    explicit = solve_observations(offsets_twin.obs, offsets_twin.options("joint-offsets"))
    block = auto.model_choice["kinematics"]
    (plain_mm, plain_deg), (auto_mm, auto_deg) = offsets_twin.error(plain), offsets_twin.error(auto)
    print(f"\nwithout correction {plain_mm:.4f} mm {plain_deg:.5f} deg, auto {auto_mm:.4f} mm {auto_deg:.5f} deg; "
          f"{_note(auto)}")
    assert block["chosen"] == "joint-offsets" and block["compared"][0] == "none"
    assert auto.refinement["kinematics"] == "joint-offsets"
    assert block["held_out_rms_px"]["joint-offsets"] * 3 < block["held_out_rms_px"]["none"]
    assert auto_mm * 3 <= plain_mm and auto_deg * 3 <= plain_deg
    np.testing.assert_allclose(auto.transform, explicit.transform, atol=1e-12)  # the very correction asked for
    assert ": joint-offsets; held-out RMS: none" in _note(auto)


@pytest.mark.slow
def test_an_exact_model_keeps_no_correction_and_the_very_answer(exact_twin, tmp_path):
    plain = solve_observations(exact_twin.obs, exact_twin.options(None))
    auto = solve_observations(exact_twin.obs, exact_twin.options("auto"))
    assert auto.model_choice["kinematics"]["chosen"] == "none"
    assert auto.refinement["kinematics"] == "none"
    np.testing.assert_array_equal(auto.transform, plain.transform)
    np.testing.assert_array_equal(auto.target, plain.target)
    assert auto.model_choice["chosen"] == plain.model_choice["chosen"]  # the intrinsics choice as without
    assert ": none; held-out RMS: none" in _note(auto)
    write_result(tmp_path / "r.yaml", auto)
    block = load_result_mapping(tmp_path / "r.yaml")["model_choice"]["kinematics"]
    assert block["chosen"] == "none" and block["compared"] == ["none", *solve.KINEMATICS]
    assert block["folds"] == 5 and block["images"] == VIEWS
    assert all(0.0 < v < 1.0 for v in block["held_out_rms_px"].values())


@pytest.mark.slow
def test_an_exact_model_eye_to_hand_keeps_no_correction_which_would_make_it_worse(exact_eye_to_hand_twin):
    twin = exact_eye_to_hand_twin
    plain = solve_observations(twin.obs, twin.options(None))
    auto = solve_observations(twin.obs, twin.options("auto"))
    explicit = solve_observations(twin.obs, twin.options("joint-offsets"))  # named: not second-guessed
    print(f"\nexact arm, eye-to-hand: without {twin.error(plain)[0]:.4f} mm, with the correction "
          f"{twin.error(explicit)[0]:.4f} mm; {_note(auto)}")
    assert auto.model_choice["kinematics"]["chosen"] == "none"
    np.testing.assert_array_equal(auto.transform, plain.transform)
    assert explicit.refinement["kinematics"] == "joint-offsets" and "kinematics" not in explicit.model_choice
    assert twin.error(explicit)[0] > twin.error(plain)[0]  # what the choice prevented


def _choose(twin: Twin, exact: bool) -> model_choice.KinematicChoice:
    """The kinematic comparison of the solve, from the intrinsics the solve chooses."""
    obs, opts = twin.obs, model_choice.options_for("file", twin.options(None))
    chosen = solve_observations(obs, twin.options(None)).model_choice["chosen"]
    x0, target0, _ = closed_form("daniilidis", obs.hand2world, obs.target2cam)
    default = solve.refine_step(obs, x0, target0, opts)
    refined = default if chosen == "file" else None
    _, _, choice, _ = solve.kinematics_choice_step(obs, x0, target0, opts, refined, chosen, default, exact=exact)
    assert choice is not None
    return choice


@pytest.mark.slow
@pytest.mark.parametrize("name", ["offsets_twin", "exact_twin", "exact_eye_to_hand_twin"])
def test_the_approximate_folds_pick_what_solved_folds_pick(name, request):
    twin = request.getfixturevalue(name)
    approximate, exact = _choose(twin, exact=False), _choose(twin, exact=True)
    assert exact.approximate == [] and "joint-offsets" in approximate.approximate
    assert approximate.chosen == exact.chosen
    assert approximate.held_out_rms_px.keys() == exact.held_out_rms_px.keys()
    for candidate, rms in exact.held_out_rms_px.items():
        assert approximate.held_out_rms_px[candidate] == pytest.approx(rms, rel=0.05), candidate


def test_auto_needs_the_robot_model_and_the_joint_angles():
    with pytest.raises(UsageError, match="the choice of a kinematic correction needs the robot's kinematic model"):
        SolveOptions(kinematics="auto")


def _figures(per_image: dict[str, np.ndarray]) -> dict[str, float]:
    return {k: float(np.sqrt(np.mean(v))) for k, v in per_image.items()}


def test_between_two_corrections_that_beat_none_the_one_that_predicts_better_is_chosen():
    """The sign test guards a correction against none (an exact model keeps none); between two
    corrections that both beat none, a held-out RMS lower by more than the tolerance decides,
    as on the issue's twin of 20 views where the DH correction predicted 8% better than the
    joint offsets in 12 of 20 images (a sign test p of 0.25) and the offsets' answer was worse
    than none's."""
    none = np.full(20, 1.0)
    offsets = np.full(20, 0.020)
    dh = np.where(np.arange(20) < 12, 0.012, 0.024)  # better in 12 of 20, RMS 8% lower
    assert model_choice.sign_test_p(dh, offsets) > 0.05
    compared = ["none", "joint-offsets", "dh"]
    per_image = {"none": none, "joint-offsets": offsets, "dh": dh}
    rms = _figures(per_image)
    assert rms["dh"] < rms["joint-offsets"] * 0.95
    assert model_choice.decide_kinematics(rms, per_image, compared) == "dh"
    # the DH correction no better than the offsets (an arm whose error is in its offsets): the simpler
    per_image = {"none": none, "joint-offsets": offsets, "dh": offsets * 1.005}
    assert model_choice.decide_kinematics(_figures(per_image), per_image, compared) == "joint-offsets"
    # neither beats none by the sign test (an exact model): none, however low a correction's RMS
    tied = np.where(np.arange(20) < 11, 0.5, 1.2)
    per_image = {"none": none, "joint-offsets": tied, "dh": tied * 0.9}
    assert model_choice.sign_test_p(tied * 0.9, none) > 0.05
    assert model_choice.decide_kinematics(_figures(per_image), per_image, compared) == "none"
