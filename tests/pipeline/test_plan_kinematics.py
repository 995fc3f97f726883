"""``handeye plan --kinematics``: stations chosen for a joint-offset or a DH correction on a UR5e.

The predicted 1-sigma of the joint offsets falls with the stations and is far below its
prior at the count the plan names; the stations spread the joints more than a plan for the
hand-eye transform alone; plan.yaml records each station's joint angles and reads back;
bad usage is one line, exit 2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core import plan as cp
from handeye_cli.core.errors import DataError
from handeye_cli.core.geometry import (
    invert_transform,
    pose_rotvec_from_transform,
    transform_from_pose_rotvec,
    transform_from_rotation_translation,
)
from handeye_cli.core.kinematics import PRESETS
from handeye_cli.io.board_file import write_board
from handeye_cli.io.camera_file import write_camera
from handeye_cli.io.plan_file import load_plan, write_plan
from handeye_cli.pipeline.plan import plan_capture, plan_kinematics
from handeye_cli.pipeline.plan_request import PlanInputs, PlanKinematicsRequest, PlanOutputs, PlanRequest, PlanSearch
from handeye_cli.pipeline.simulate import PRINT_MARGIN_M, default_rig

from ..conftest import one_line_error

UR5E = PRESETS["ur5e"]
#: The start: a UR5e in its usual configuration, the tool pointing down, the camera 0.5 m above the board.
START_JOINTS_RAD = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])
CANDIDATES = 300


def ur5e_plan_setup() -> cp.PlanSetup:
    """The simulator's eye-in-hand camera and board on a UR5e at :data:`START_JOINTS_RAD`."""
    rig = default_rig("eye-in-hand")
    start = UR5E.tcp2base(START_JOINTS_RAD)
    w, h = rig.board.size_m
    cam2target = transform_from_rotation_translation(np.eye(3), [w / 2, h / 2, -0.5])
    target2base = start @ rig.cam2hand @ invert_transform(cam2target)
    return cp.PlanSetup("eye-in-hand", start, rig.cam2hand, target2base, rig.board, rig.camera)


_CACHE: dict[str, object] = {}


def ur5e_candidates() -> tuple[cp.PlanSetup, cp.PlanConstraints, cp.Candidates, cp.PlanKinematics]:
    """Candidates with their joint angles, and the joint-offset correction (cached: deterministic)."""
    if "cand" not in _CACHE:
        ps = ur5e_plan_setup()
        distance = cp.default_distance_range(ps.board, ps.camera, border_m=PRINT_MARGIN_M)
        c = cp.PlanConstraints(distance_m=distance, border_m=PRINT_MARGIN_M)
        kin = plan_kinematics(PlanKinematicsRequest("joint-offsets", UR5E), ps.gripper2base_start)
        cand = cp.with_joint_angles(cp.generate_candidates(ps, c, np.random.default_rng(0), count=CANDIDATES), kin)
        _CACHE["cand"] = (ps, c, cand, kin)
    return _CACHE["cand"]  # type: ignore[return-value]


def test_the_start_joints_are_found_from_the_reference_configuration():
    ps, _, cand, kin = ur5e_candidates()
    np.testing.assert_allclose(kin.start_joints_rad, START_JOINTS_RAD, atol=1e-9)
    np.testing.assert_allclose(kin.prior_sigma, np.full(4, math.radians(0.5)))
    # every candidate kept has joint angles that put the TCP at its pose
    np.testing.assert_allclose(UR5E.tcp2base(cand.joints_rad), cand.gripper2base, atol=1e-9)
    assert len(cand) + sum(cand.dropped.values()) == CANDIDATES


def test_kinematic_sigmas_fall_with_the_stations_and_are_far_below_the_prior_at_the_count_named():
    ps, c, cand, kin = ur5e_candidates()
    plan = cp.plan_stations(ps, c, cp.PlanNoise(), cand, 12, kinematics=kin)
    k = plan.kinematic
    assert k is not None and k.sigma_by_stations.shape == (10, 4)
    # information only adds: never rises, and falls by more than half from 3 to 12 stations
    assert np.all(np.diff(k.sigma_by_stations, axis=0) <= 1e-12)
    assert np.all(k.sigma_by_stations[-1] < 0.5 * k.sigma_by_stations[0])
    needed = k.stations_needed
    assert needed is not None and 3 <= needed <= 12
    limit = cp.KINEMATIC_FRACTION * kin.prior_sigma
    assert np.all(k.sigma_by_stations[needed - 3] < limit)
    if needed > 3:  # the smallest such count
        assert np.any(k.sigma_by_stations[needed - 4] >= limit)
    assert np.all(k.sigma < 0.1 * kin.prior_sigma)
    # the joint angles recorded are the stations'
    np.testing.assert_allclose(UR5E.tcp2base(k.joints_rad), plan.gripper2base, atol=1e-9)


def test_a_count_beyond_the_plan_is_searched_among_the_candidates():
    ps, c, cand, kin = ur5e_candidates()
    strict = cp.PlanKinematics(kin.kind, kin.model, kin.start_joints_rad, kin.prior_sigma, fraction=0.05)
    k = cp.plan_stations(ps, c, cp.PlanNoise(), cand, 4, kinematics=strict).kinematic
    assert k is not None and k.stations_needed is not None and k.stations_needed > 4
    assert np.any(k.sigma >= strict.fraction * strict.prior_sigma)  # 4 stations do not get there
    # a plan of the count named gets there within its stations
    again = cp.plan_stations(ps, c, cp.PlanNoise(), cand, k.stations_needed, kinematics=strict).kinematic
    assert again is not None and again.stations_needed is not None and again.stations_needed <= k.stations_needed
    # a fraction no count reaches: "more than" the most searched
    never = cp.PlanKinematics(kin.kind, kin.model, kin.start_joints_rad, kin.prior_sigma, fraction=1e-6)
    k = cp.plan_stations(ps, c, cp.PlanNoise(), cand, 4, kinematics=never).kinematic
    assert k is not None and k.stations_needed is None and k.searched == min(len(cand), cp.MAX_KINEMATIC_STATIONS)


def test_a_kinematic_plan_in_another_order_keeps_its_joint_angles_with_its_stations():
    ps, c, cand, kin = ur5e_candidates()
    plan = cp.plan_stations(ps, c, cp.PlanNoise(), cand, 8, kinematics=kin)
    order = np.arange(8)[::-1]
    again = cp.plan_in_order(plan, order)
    assert plan.kinematic is not None and again.kinematic is not None
    np.testing.assert_array_equal(again.kinematic.joints_rad, plan.kinematic.joints_rad[order])
    np.testing.assert_allclose(UR5E.tcp2base(again.kinematic.joints_rad), again.gripper2base, atol=1e-9)
    # the same set: the same prediction from all 8; after k < 8 that of the new order's first k
    np.testing.assert_allclose(again.kinematic.sigma, plan.kinematic.sigma, rtol=1e-9)
    info = cp.station_information(ps, plan.noise, again.target2cam, kin.jacobians(again.kinematic.joints_rad))
    prior = np.zeros((16, 16))
    prior[12:, 12:] = kin.prior_information
    np.testing.assert_allclose(again.kinematic.sigma_by_stations, cp.sigmas_by_stations(ps, info, prior=prior)[:, 12:],
                               rtol=1e-9)


def test_the_kinematic_plan_spreads_the_joints_more_than_a_plan_for_the_answer_alone():
    ps, c, cand, kin = ur5e_candidates()
    n = 12
    kinematic = cp.plan_stations(ps, c, cp.PlanNoise(), cand, n, kinematics=kin)
    plain = cp.plan_stations(ps, c, cp.PlanNoise(), cand, n)
    index = {g.tobytes(): k for k, g in enumerate(cand.gripper2base)}
    plain_joints = cand.joints_rad[[index[g.tobytes()] for g in plain.gripper2base]]
    assert kinematic.kinematic is not None
    spread_kinematic = np.std(kinematic.kinematic.joints_rad[:, 1:5], axis=0)
    spread_plain = np.std(plain_joints[:, 1:5], axis=0)
    assert spread_kinematic.mean() > spread_plain.mean()
    # and its joint offsets are better determined than the plain plan's stations would give
    info = cp.station_information(ps, cp.PlanNoise(), plain.target2cam, kin.jacobians(plain_joints)).sum(axis=0)
    info[12:, 12:] += kin.prior_information
    plain_sigma = cp.predicted_sigmas(ps, info)[12:]
    assert np.max(kinematic.kinematic.sigma) < np.max(plain_sigma)


def _files(folder):
    ps = ur5e_plan_setup()
    write_board(folder / "board.yaml", ps.board)
    write_camera(folder / "camera.yaml", ps.camera)
    return ps


def test_plan_yaml_records_the_kinematics_and_each_stations_joint_angles(tmp_path):
    ps = _files(tmp_path)
    inputs = PlanInputs("eye-in-hand", tmp_path / "board.yaml", tmp_path / "camera.yaml",
                        cam2gripper=pose_rotvec_from_transform(ps.cam2hand),
                        target2base=pose_rotvec_from_transform(ps.target2world))
    request = PlanRequest(pose_rotvec_from_transform(ps.gripper2base_start), inputs, search=PlanSearch(stations=6),
                          outputs=PlanOutputs(out=tmp_path / "plan.yaml"),
                          kinematics=PlanKinematicsRequest("joint-offsets", UR5E))
    outcome = plan_capture(request)
    kin = outcome.plan.kinematic
    assert kin is not None and any("candidates have joint angles" in note for note in outcome.notes)
    loaded = load_plan(tmp_path / "plan.yaml")
    assert loaded.joints_rad is not None and loaded.joints_rad.shape == (6, 6)
    np.testing.assert_allclose(loaded.joints_rad, kin.joints_rad, atol=1e-12)
    # the joint angles put the model's TCP at the stations' poses
    np.testing.assert_allclose(UR5E.tcp2base(loaded.joints_rad), transform_from_pose_rotvec(loaded.tcp_poses),
                               atol=1e-9)
    block = loaded.data["kinematics"]
    assert block["kind"] == "joint-offsets" and block["robot_model"] == UR5E.name
    assert block["parameters"] == ["joint2_offset_rad", "joint3_offset_rad", "joint4_offset_rad", "joint5_offset_rad"]
    assert block["stations_needed"] == kin.stations_needed
    np.testing.assert_allclose(block["sigma"], kin.sigma)
    np.testing.assert_allclose(block["start_joints_rad"], START_JOINTS_RAD, atol=1e-9)


def test_a_plan_with_joint_angles_on_some_stations_only_is_refused(tmp_path):
    ps = _files(tmp_path)
    inputs = PlanInputs("eye-in-hand", tmp_path / "board.yaml", tmp_path / "camera.yaml",
                        cam2gripper=pose_rotvec_from_transform(ps.cam2hand),
                        target2base=pose_rotvec_from_transform(ps.target2world))
    plan_capture(PlanRequest(pose_rotvec_from_transform(ps.gripper2base_start), inputs, search=PlanSearch(stations=4),
                             outputs=PlanOutputs(out=tmp_path / "plan.yaml"),
                             kinematics=PlanKinematicsRequest("joint-offsets", UR5E)))
    data = yaml.safe_load((tmp_path / "plan.yaml").read_text())
    del data["stations"][2]["joints_rad"]
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(DataError, match=r"stations\[2\] has no joints_rad"):
        load_plan(tmp_path / "bad.yaml")
    data = yaml.safe_load((tmp_path / "plan.yaml").read_text())
    data["stations"][1]["joints_rad"][0] = 1e300
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(DataError, match=r"stations\[1\]\.joints_rad must be a list of joint angles"):
        load_plan(tmp_path / "bad.yaml")


@pytest.fixture(scope="module")
def cell_args(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan-kinematics")
    ps = _files(folder)
    text = lambda a2b: ",".join(f"{v:.9f}" for v in pose_rotvec_from_transform(a2b))  # noqa: E731
    return folder, ["plan", "--board", folder / "board.yaml", "--camera", folder / "camera.yaml", "--start-pose",
                    text(ps.gripper2base_start), "--cam2gripper", text(ps.cam2hand), "--target2base",
                    text(ps.target2world)]


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_the_command_prints_the_kinematic_prediction_and_the_stations_needed(cell_args, tmp_path):
    _, args = cell_args
    res = run(*args, "--stations", "5", "--kinematics", "joint-offsets", "--robot-model", "ur5e",
              "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 0, res.stderr
    assert "kinematic correction joint-offsets (UR5e (nominal DH)): predicted 1-sigma [deg] joint2 " in res.output
    assert "the correction needs " in res.output
    assert "candidates have joint angles from the start's configuration" in res.output
    data = yaml.safe_load((tmp_path / "plan.yaml").read_text())
    assert all(len(station["joints_rad"]) == 6 for station in data["stations"])


@pytest.mark.parametrize("extra, message", [
    (["--kinematics", "joint-offsets"], "--kinematics plans for the robot's kinematic model: give --robot-model"),
    (["--kinematics", "joint-offsets", "--robot-model", "ur99"], "'ur99' is neither a robot preset"),
    (["--kinematics", "joint-offsets", "--robot-model", "no/such.urdf"], "is neither a robot preset"),
    (["--robot-model", "ur5e"], "--robot-model and --start-joints-rad are for a kinematic plan"),
    (["--kinematics", "joint-offsets", "--robot-model", "ur5e", "--start-joints-rad", "1,2,3"], "6 joint angles"),
    (["--kinematics", "joint-offsets", "--robot-model", "ur5e", "--robot-dof", "4"], "6-axis arm"),
])
def test_bad_kinematic_usage_is_one_line_exit_2_and_nothing_written(cell_args, tmp_path, extra, message):
    _, args = cell_args
    res = run(*args, "--stations", "4", *extra, "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 2, res.output
    assert message in one_line_error(res)
    assert not (tmp_path / "plan.yaml").exists()


@pytest.mark.slow
def test_a_twin_on_the_planned_stations_recovers_the_offsets_within_the_predicted_sigma():
    """A UR5e twin whose joint offsets are off: corners projected from the true arm's poses at the
    planned joint angles, the poses reported by the nominal model, solved with the correction."""
    from dataclasses import replace

    from handeye_cli.core.kinematics import PerturbedArm
    from handeye_cli.pipeline.plan import simulate_observations
    from handeye_cli.pipeline.simulate import perturb
    from handeye_cli.pipeline.solve import SolveOptions, solve_observations

    ps, c, cand, kin = ur5e_candidates()
    noise = cp.PlanNoise()
    plan = cp.plan_stations(ps, c, noise, cand, 17, kinematics=kin)
    assert plan.kinematic is not None
    q = plan.kinematic.joints_rad
    predicted_deg = np.degrees(plan.kinematic.sigma)
    errors_deg = []
    for seed in range(8):
        arm = PerturbedArm.drawn("ur5e", np.random.default_rng(seed), link_error_mm=(0.0, 0.0))
        rng = np.random.default_rng(100 + seed)
        obs = simulate_observations(ps, arm.true.tcp2base(q), noise, rng)  # what the camera sees: the true arm
        assert len(obs.images) == 17
        reported = np.array([perturb(g, rng, noise.robot_sigma_m, noise.robot_sigma_rad)
                             for g in arm.nominal.tcp2base(q)])  # what the controller says: the nominal model
        obs = replace(obs, gripper2base=reported)
        result = solve_observations(obs, SolveOptions(kinematics="joint-offsets", robot_model=arm.nominal,
                                                      joint_angles_rad=dict(zip(obs.images, q))))
        estimated = np.array([result.refinement[f"joint_offset_{k}_deg"] for k in range(2, 6)])
        errors_deg.append(estimated - np.degrees(arm.delta.theta_rad[1:5]))
    z = np.array(errors_deg) / predicted_deg  # (8, 4): errors in units of the predicted 1-sigma
    rms = float(np.sqrt(np.mean(z**2)))
    print(f"\npredicted 1-sigma of the offsets of joints 2-5 [deg]: {np.round(predicted_deg, 4)}; "
          f"errors / predicted 1-sigma over 8 twins: rms {rms:.2f}, largest {np.abs(z).max():.2f}")
    # 32 errors: their rms is 1 within about 25% (chi-square of 32), a model error would make it far larger;
    # the bounds leave room for the solve's own noise estimate and the linearisation
    assert 0.5 < rms < 1.6
    assert np.abs(z).max() < 4.0


# ------------------------------------------------------------------ --kinematics dh


def ur5e_dh() -> cp.PlanKinematics:
    """The DH correction on the UR5e at :data:`START_JOINTS_RAD` (the solve's parameters and priors)."""
    ps, _, _, _ = ur5e_candidates()
    return plan_kinematics(PlanKinematicsRequest("dh", UR5E), ps.gripper2base_start)


def dh_plan() -> cp.Plan:
    """12 stations for the DH correction among :func:`ur5e_candidates` (cached: deterministic)."""
    if "dh" not in _CACHE:
        ps, c, cand, _ = ur5e_candidates()
        _CACHE["dh"] = cp.plan_stations(ps, c, cp.PlanNoise(), cand, 12, kinematics=ur5e_dh())
    return _CACHE["dh"]  # type: ignore[return-value]


def test_a_dh_plan_has_the_solves_parameters_and_priors():
    from handeye_cli.pipeline.solve import SolveOptions, kinematic_parameters

    dh = ur5e_dh()
    solved = kinematic_parameters(SolveOptions(kinematics="dh", robot_model=UR5E, joint_angles_rad={}))
    assert len(solved) == 16
    # the same parameters in the same order: the plan's names are the solve's labels with the SI unit
    assert [name.removeprefix("dh_").rsplit("_", 1)[0] for name in dh.parameter_names] == [p.label for p in solved]
    assert dh.parameter_units == tuple("rad" if p.label.startswith(("theta", "alpha")) else "m" for p in solved)
    np.testing.assert_allclose(dh.prior_sigma, [p.prior_sigma for p in solved], rtol=1e-12)
    # the Jacobians the plan predicts with are the solve's columns at the same joint angles
    from handeye_cli.core.model import Observations
    from handeye_cli.pipeline.solve import kinematic_terms

    q = np.array([START_JOINTS_RAD, START_JOINTS_RAD + 0.3])
    ps = ur5e_plan_setup()
    obs = Observations("eye-in-hand", ["a.png", "b.png"], [], UR5E.tcp2base(q), np.tile(np.eye(4), (2, 1, 1)),
                       [0.0, 0.0], ps.camera, {})
    jacobians, priors = kinematic_terms(obs, SolveOptions(kinematics="dh", robot_model=UR5E,
                                                          joint_angles_rad={"a.png": q[0], "b.png": q[1]}))
    np.testing.assert_array_equal(dh.jacobians(q), jacobians)
    np.testing.assert_array_equal(dh.prior_sigma, priors)


def test_the_score_weighs_dh_angles_as_rotations_and_lengths_as_translations():
    weights = cp.score_weights(0.5, ur5e_dh().parameter_units)
    np.testing.assert_allclose(weights[:6], [1, 1, 1, 0.25, 0.25, 0.25])
    units = ur5e_dh().parameter_units
    np.testing.assert_allclose(weights[12:], [0.25 if u == "rad" else 1.0 for u in units])
    assert set(weights[12:]) == {0.25, 1.0}
    # the selection is not left to guess the units
    ps, _, cand, _ = ur5e_candidates()
    info = cp.station_information(ps, cp.PlanNoise(), cand.target2cam[:20], ur5e_dh().jacobians(cand.joints_rad[:20]))
    with pytest.raises(ValueError, match="units of 16 kinematic parameters"):
        cp.select_stations(info, 5, 0.5)


def test_dh_sigmas_fall_with_the_stations_and_the_count_named_is_true():
    ps, c, cand, _ = ur5e_candidates()
    dh = ur5e_dh()
    k = dh_plan().kinematic
    assert k is not None and k.sigma_by_stations.shape == (10, 16)
    assert np.all(np.diff(k.sigma_by_stations, axis=0) <= 1e-12)
    assert np.all(k.sigma_by_stations[-1] < 0.7 * k.sigma_by_stations[0])
    limit = dh.fraction * dh.prior_sigma
    if k.stations_needed is not None:
        assert np.all(k.sigma_by_stations[min(k.stations_needed, 12) - 3] < limit) or k.stations_needed > 12
    else:
        # "more than N": true, for even every candidate at once leaves a parameter above the fraction
        assert k.searched == min(len(cand), cp.MAX_KINEMATIC_STATIONS)
        info = cp.station_information(ps, cp.PlanNoise(), cand.target2cam, dh.jacobians(cand.joints_rad)).sum(axis=0)
        info[12:, 12:] += dh.prior_information
        assert np.any(cp.predicted_sigmas(ps, info)[12:] >= limit)
    # a fraction the candidates reach (the solve's "pinned down", 0.3): beyond the 12 planned, a plan of the
    # count named gets there within its stations
    pinned = cp.PlanKinematics("dh", UR5E, dh.start_joints_rad, dh.prior_sigma, fraction=0.3)
    k = cp.plan_stations(ps, c, cp.PlanNoise(), cand, 12, kinematics=pinned).kinematic
    assert k is not None and k.stations_needed is not None and k.stations_needed > 12
    assert np.any(k.sigma >= 0.3 * dh.prior_sigma)  # 12 stations do not get there
    again = cp.plan_stations(ps, c, cp.PlanNoise(), cand, k.stations_needed, kinematics=pinned).kinematic
    assert again is not None and again.stations_needed is not None and again.stations_needed <= k.stations_needed
    assert np.all(again.sigma_by_stations[again.stations_needed - 3] < 0.3 * dh.prior_sigma)
    assert np.any(again.sigma_by_stations[again.stations_needed - 4] >= 0.3 * dh.prior_sigma)


def test_the_dh_plan_spreads_the_joints_more_than_a_plan_for_the_answer_alone():
    ps, c, cand, _ = ur5e_candidates()
    dh = ur5e_dh()
    plan = dh_plan()
    plain = cp.plan_stations(ps, c, cp.PlanNoise(), cand, 12)
    index = {g.tobytes(): k for k, g in enumerate(cand.gripper2base)}
    plain_joints = cand.joints_rad[[index[g.tobytes()] for g in plain.gripper2base]]
    assert plan.kinematic is not None

    def spread_rad(q):
        """The joints 1-5's spread in every direction at once: det(their covariance)^(1/10), radians."""
        return float(np.linalg.det(np.cov(q[:, :5].T)) ** 0.1)

    # the DH parameters need the joints to move independently, not together: over 8 draws of the
    # candidates this spread is 12.0-13.1 deg for a dh plan, 8.5-11.1 deg for a plain one (the mean
    # of the joints' own spreads is not larger in 3 of the 8)
    assert spread_rad(plan.kinematic.joints_rad) > 1.2 * spread_rad(plain_joints)
    # its DH parameters are better determined than from the plain plan's stations, relative to their priors
    info = cp.station_information(ps, cp.PlanNoise(), plain.target2cam, dh.jacobians(plain_joints)).sum(axis=0)
    info[12:, 12:] += dh.prior_information
    plain_ratio = cp.predicted_sigmas(ps, info)[12:] / dh.prior_sigma
    assert np.max(plan.kinematic.sigma / dh.prior_sigma) < np.max(plain_ratio)


def test_a_dh_plan_yaml_names_its_parameters_with_their_units(tmp_path):
    plan = dh_plan()
    kin = plan.kinematic
    assert kin is not None
    write_plan(tmp_path / "plan.yaml", plan)
    loaded = load_plan(tmp_path / "plan.yaml")
    np.testing.assert_allclose(loaded.joints_rad, kin.joints_rad, atol=1e-12)
    block = loaded.data["kinematics"]
    assert block["kind"] == "dh" and block["parameters"] == ur5e_dh().parameter_names
    assert block["parameters"][:5] == ["dh_theta_2_rad", "dh_theta_3_rad", "dh_theta_4_rad", "dh_theta_5_rad",
                                       "dh_d_2_m"]
    np.testing.assert_allclose(block["prior_sigma"], ur5e_dh().prior_sigma)
    np.testing.assert_allclose(block["sigma"], kin.sigma)
    np.testing.assert_allclose([row["sigma"] for row in block["sigma_by_stations"]], kin.sigma_by_stations)
    assert block["stations_needed"] == kin.stations_needed and block["stations_searched"] == kin.searched


def test_the_command_prints_the_dh_prediction_in_deg_and_mm(cell_args, tmp_path):
    _, args = cell_args
    # turns of at most 30 deg: not even every candidate at once pins the lengths down, said at once
    res = run(*args, "--stations", "4", "--max-rotation-deg", "30", "--kinematics", "dh", "--robot-model", "ur5e",
              "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 0, res.stderr
    line = next(text for text in res.output.splitlines() if text.startswith("kinematic correction dh"))
    assert "predicted 1-sigma [deg] theta_2 " in line and "; [mm] d_2 " in line and "(prior 0.5 deg, 1 mm)" in line
    assert "the correction needs more than 200 stations" in res.output


def test_a_dh_plan_for_a_urdf_model_is_one_line_exit_2(cell_args, tmp_path):
    from tests.io.test_robot_model import dh_urdf

    _, args = cell_args
    (tmp_path / "ur5e.urdf").write_text(dh_urdf())
    res = run(*args, "--stations", "4", "--kinematics", "dh", "--robot-model", tmp_path / "ur5e.urdf",
              "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 2, res.output
    assert "has no DH parameters (a URDF chain): the dh correction needs a DH model" in one_line_error(res)
    assert not (tmp_path / "plan.yaml").exists()
