"""The default solve chooses its model by held-out prediction (pipeline/model_choice.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handeye_cli.core.refine import RefineStart
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.session import SessionPaths
from handeye_cli.pipeline import model_choice
from handeye_cli.pipeline.observe import observe_session, subset_observations
from handeye_cli.pipeline.solve import SolveOptions, solve_observations

from ..conftest import ROOT, shared_session


def _observe(session, setup="eye-in-hand"):
    return observe_session(SessionPaths(session / "images", session / "robot.csv"), load_board(session / "board.yaml"),
                           load_camera(session / "camera.yaml"), setup, jobs=2)


@pytest.fixture(scope="module")
def sample_obs():
    return _observe(ROOT / "calib_data")


def test_true_intrinsics_keep_the_default_and_its_answer(sample_obs):
    """On the rendered sample (true intrinsics) no model predicts significantly better:
    the default stays, with the very answer the solve gives without the comparison."""
    chosen = solve_observations(sample_obs)
    plain = solve_observations(sample_obs, SolveOptions(choose_model=False))
    assert chosen.model_choice["chosen"] == "file"
    assert set(chosen.model_choice["held_out_rms_px"]) == set(model_choice.MODELS)
    np.testing.assert_array_equal(chosen.transform, plain.transform)
    assert any(n.startswith("model chosen by held-out prediction") for n in chosen.notes)


@pytest.mark.parametrize("options", [
    SolveOptions(check_focal_length=False),  # --fixed-intrinsics
    SolveOptions(refine_intrinsics="focal"),  # --refine-intrinsics focal
    SolveOptions(refine=False),  # --no-refine
    SolveOptions(method="park"),  # --method park
])
def test_an_explicit_model_skips_the_comparison(sample_obs, options):
    assert solve_observations(sample_obs, options).model_choice == {}


def test_intrinsics_calibrated_from_the_same_images_skip_the_comparison(sample_obs):
    calibrated = replace(sample_obs, camera=replace(sample_obs.camera, source="calibrated"))
    assert not model_choice.applies(calibrated, SolveOptions())


@pytest.mark.slow
def test_a_camera_file_without_a_lens_model_is_noticed_and_the_lens_refined():
    """rosi_charuco's camera file has no distortion: the default refines the lens model
    (held out 2.3 px against 5.6 px with the file) and says what to run."""
    obs = _observe(shared_session("rosi_charuco"), "eye-to-hand")
    result = solve_observations(obs)
    rms = result.model_choice["held_out_rms_px"]
    assert result.model_choice["chosen"] == "lens"
    assert rms["lens"] < 0.5 * rms["file"]
    assert result.camera.source.endswith("+refined")
    assert any("no lens distortion model" in w and "handeye intrinsics" in w for w in result.warnings)


def test_the_choice_is_written_into_the_result_file(sample_obs, tmp_path):
    from handeye_cli.io.result_file import load_result_mapping, write_result

    result = solve_observations(sample_obs)
    write_result(tmp_path / "r.yaml", result)
    block = load_result_mapping(tmp_path / "r.yaml")["model_choice"]
    assert block["chosen"] == "file" and block["folds"] == 5 and block["images"] == 20
    assert set(block["held_out_rms_px"]) == set(model_choice.MODELS)
    assert all(0.0 < v < 5.0 for v in block["held_out_rms_px"].values())


def test_the_folds_are_approximated_and_pick_what_solved_folds_pick(sample_obs):
    """The default solve's comparison takes one Gauss-Newton step per fold from its own
    refinement instead of solving 25 folds: its figures are within 1% of the solved folds'
    (the candidates differ by less than that here: the rule, not the approximation, keeps
    them apart), marked as approximate in the note and the result, and the pick is the same."""
    result = solve_observations(sample_obs)
    exact = model_choice.choose_model(sample_obs, SolveOptions(), solve_observations, exact=True)
    block = result.model_choice
    assert exact.approximate == [] and set(block["approximate"]) == {"file", "fixed", "focal", "pinhole", "lens"}
    assert block["chosen"] == exact.chosen == "file"
    for model, rms in exact.held_out_rms_px.items():
        assert block["held_out_rms_px"][model] == pytest.approx(rms, rel=0.01), model
    note = next(n for n in result.notes if n.startswith("model chosen by held-out prediction"))
    assert "approximated by a Gauss-Newton step" in note and "fx, fy ~" in note
    assert "closed form, not refined ~" not in note  # its folds are solved


def test_more_images_than_compared_start_from_the_solve_on_all_of_them(rng):
    """Beyond MAX_IMAGES the comparison looks at 30 images, still starting from the solve's
    refinement on all of them (no refinement of its own), and picks what the exact folds pick."""
    from ..synthetic import synthetic

    syn = synthetic(rng, "eye-in-hand", n=40, pixel_sigma=0.1, robot_mm=0.1, robot_deg=0.01)
    obs = replace(syn.obs, camera=replace(syn.obs.camera, source="file"))
    result = solve_observations(obs, SolveOptions(keep_all=True))
    exact = model_choice.choose_model(obs, SolveOptions(keep_all=True), solve_observations, exact=True)
    assert result.model_choice["images"] == exact.images == model_choice.MAX_IMAGES
    assert result.model_choice["approximate"]
    assert result.model_choice["chosen"] == exact.chosen


@pytest.mark.slow
def test_a_close_call_is_decided_by_solved_folds():
    """visp_eye_in_hand (8 images): approximately, fx, fy refined predict 1.9% better than
    the camera file in 7 of 8 images (p 0.035, a pass); solved, they do not pass. Such a
    close call is solved: the file stays, as with every fold solved."""
    obs = _observe(shared_session("visp_eye_in_hand"))
    result = solve_observations(obs)
    block = result.model_choice
    assert block["chosen"] == "file"
    assert "focal" not in block["approximate"] and "file" not in block["approximate"]


@pytest.mark.parametrize("model", ["file", "lens"])
def test_exact_folds_started_from_the_full_solve_land_where_the_closed_form_ones_do(sample_obs, model):
    """An exact fold starts from the solve on all the images (its X, target pose, robot
    corrections, and Gauss-Newton's damping) instead of the fold's closed form: the same fold
    optimum, to the refinement's stopping test (a relative cost change of 1e-8), image by image;
    the closed form stays what the fold's refinement must beat."""
    from handeye_cli.pipeline.closed_form import closed_form
    from handeye_cli.pipeline.solve import refine_step

    x0, target0, _ = closed_form("daniilidis", sample_obs.hand2world, sample_obs.target2cam)
    default = refine_step(sample_obs, x0, target0, model_choice.options_for("file", SolveOptions()))
    full = model_choice.FullSolve.from_solve(default.transform, default.target, default.camera, default.info, True,
                                             default.robot_corrections)
    assert full is not None and full.robot_corrections is not None
    base = SolveOptions(keep_all=True, check_conventions=False, robot_sigma_mm=full.robot_sigma_mm,
                        robot_sigma_deg=full.robot_sigma_deg)
    options = model_choice.options_for(model, base)
    cold, count = model_choice.held_out_errors(sample_obs, options, 5, solve_observations)
    warm, count_warm = model_choice.held_out_errors(sample_obs, options, 5, solve_observations, full)
    np.testing.assert_array_equal(count, count_warm)
    np.testing.assert_allclose(warm, cold, rtol=1e-4)  # per image (here within 1e-5)
    assert np.sqrt(warm.sum() / count.sum()) == pytest.approx(np.sqrt(cold.sum() / count.sum()), rel=1e-6)
    # one fold, solved both ways: the same answer; the same closed form and cost to beat
    train = np.setdiff1d(np.arange(len(sample_obs.images)), model_choice.folds_of(len(sample_obs.images), 5)[0])
    part = subset_observations(sample_obs, train)
    start = RefineStart(full.transform, full.target, full.robot_corrections[train], damping=model_choice.FOLD_DAMPING)
    a = solve_observations(part, options)
    b = solve_observations(part, replace(options, refine_start=start))
    assert a.method == b.method == "daniilidis+refined"
    np.testing.assert_array_equal(a.closed_form[0], b.closed_form[0])
    assert a.refinement["cost_closed_form"] == b.refinement["cost_closed_form"]
    assert b.refinement["cost_refined"] == pytest.approx(a.refinement["cost_refined"], rel=1e-7)
    np.testing.assert_allclose(b.transform[:3, 3], a.transform[:3, 3], atol=1e-6)  # metres
    np.testing.assert_allclose(b.transform[:3, :3], a.transform[:3, :3], atol=1e-6)


def test_a_close_call_solves_only_the_folds_it_needs():
    """Beyond MAX_IMAGES, with the closed form a close call (this synthetic session of 40
    images: ~0.8% below the file, by approximate figures): the closed form's folds are already
    exact (``closed_form_errors``) and are not solved again; the compared images' noise levels
    come from one solve without the focal check (they are estimated before it), started from
    the solve on all the images; the default's five folds start from it too. The pick and the
    figures are those of every fold solved."""
    from handeye_cli.pipeline.closed_form import closed_form
    from handeye_cli.pipeline.solve import refine_step

    from ..synthetic import synthetic

    syn = synthetic(np.random.default_rng(0), "eye-in-hand", n=40, pixel_sigma=0.1, robot_mm=0.1, robot_deg=0.01)
    obs = replace(syn.obs, camera=replace(syn.obs.camera, source="file"))
    options = SolveOptions(keep_all=True)
    x0, target0, _ = closed_form("daniilidis", obs.hand2world, obs.target2cam)
    default = refine_step(obs, x0, target0, model_choice.options_for("file", options))
    full = model_choice.FullSolve.from_solve(default.transform, default.target, default.camera, default.info, True,
                                             default.robot_corrections)
    calls = []

    def solve(part, opts):
        calls.append((len(part.images), opts.refine, opts.check_focal_length, opts.refine_start))
        return solve_observations(part, opts)

    choice = model_choice.choose_model(obs, options, solve, full=full)
    assert set(choice.approximate) == {"focal", "pinhole", "lens"}  # file and the closed form: exact
    assert all(refine for _, refine, _, _ in calls)  # no closed form solved
    noise, *folds = calls
    assert noise[:3] == (model_choice.MAX_IMAGES, True, False) and noise[3] is not None
    assert len(folds) == 5 and all(focal and start is not None and start.robot_corrections.shape == (n, 6)
                                   for n, _, focal, start in folds)
    exact = model_choice.choose_model(obs, options, solve_observations, exact=True)
    assert choice.chosen == exact.chosen
    for model in ("file", "closed-form"):
        assert choice.held_out_rms_px[model] == pytest.approx(exact.held_out_rms_px[model], rel=1e-6), model


def test_the_closed_form_folds_are_solved_at_once_as_one_by_one(rng):
    # closed_form_errors solves its folds in one batch: each fold's X and board pose are those
    # of closed_form on its training images alone
    from handeye_cli.core import daniilidis
    from handeye_cli.core.numeric import complement
    from handeye_cli.pipeline.closed_form import closed_form, daniilidis_folds

    from ..synthetic import synthetic

    obs = synthetic(rng, "eye-in-hand", n=14, robot_mm=0.3, robot_deg=0.03).obs
    h, t = obs.hand2world, obs.target2cam
    a, b, pairs = daniilidis.motions_from_poses(h, t)
    tests = model_choice.folds_of(14, 5)
    answers = daniilidis_folds(h, t, a, b, pairs, tests)
    assert answers is not None and len(answers) == 5
    for test, (x, target) in zip(tests, answers):
        train = complement(14, test)
        x1, target1, _ = closed_form("daniilidis", h[train], t[train])
        assert np.abs(x - x1).max() < 1e-12 and np.abs(target - target1).max() < 1e-12
    # one training image: no motion, no answer (closed_form on that fold says why)
    assert daniilidis_folds(h, t, a, b, pairs, [np.arange(1, 14)]) is None
