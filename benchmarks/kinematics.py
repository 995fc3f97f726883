"""The hand-eye error a wrong robot model makes: joint-space sessions of exact and perturbed UR5e arms.

    python benchmarks/kinematics.py [--seeds 20] [--poses 35] [--size 960x720] [--setup eye-in-hand] [--cache DIR]
                                    [--link-error-mm 0.2,0.5]

For every seed and setup a joint-space session is rendered
(:mod:`handeye_cli.pipeline.simulate_joints`) of an arm whose true DH differs from the
nominal UR5e by a seeded draw of joint offsets of 0.05-0.1 deg and link errors of 0.2-0.5 mm
(:func:`handeye_cli.core.kinematics.perturbed_dh`; ``--link-error-mm 0,0``: the same joint
offsets, no link errors). The camera sees the board from the true
kinematics; ``robot.csv``'s pose columns are the nominal model's, as a controller (or a
ROS URDF without the factory calibration) reports them. The board is detected once, with
the true intrinsics (the session's camera.yaml), and solved without and with the joint-offset
correction (``SolveOptions(kinematics="joint-offsets")``: the offsets of joints 2-5 estimated with
the hand-eye transform, from robot.csv's joint angles and the nominal model) and with the DH
correction (``SolveOptions(kinematics="dh")``: the 16 DH parameters of a UR the data can tell
apart, :func:`handeye_cli.core.kinematics.dh_identifiability`), twice:

* perturbed: from the pose columns of robot.csv;
* exact: from the true poses (ground_truth.yaml's ``gripper2base_true``), which is what an
  arm that is its nominal model reports for the same views: the exact arm's session of
  the same seed has the same views and images, other joint angles reaching them
  (tests/pipeline/test_simulate_joints.py checks this), so it is not rendered again; its
  joint angles are the nominal model's inverse kinematics of the true poses.

The table gives the median over seeds of the cam2gripper (cam2base) error and of the robot
pose error the model makes (reported TCP pose against the true one, the mean over a session's
views). The first and the last joint's offsets cannot be estimated (the unknowns take them
up: :func:`handeye_cli.pipeline.solve.kinematic_terms`), so the errors are against the true
transform in the frames the model's joint angles define
(:func:`handeye_cli.pipeline.solve.transform_in_model_frames`), the "raw" column against the
true transform itself. The link errors (d, a) are not corrected by joint offsets. The DH
correction leaves out more (link 1's theta and d, link 6's four, d_3 and d_4 merged into d_2), so
its answer is compared with the truth in its own corrected frames
(:func:`handeye_cli.core.kinematics.dh_delta_in_model_frames`,
:func:`handeye_cli.pipeline.solve.transform_in_corrected_frames`), and so is the uncorrected answer
in the "without, DH frames" column; "pinned" counts the estimated DH parameters whose posterior
1-sigma is under :data:`handeye_cli.pipeline.solve.PINNED_SIGMA_RATIO` of the prior's, "worst
link error" is the largest miss of an estimated d or a against the value it converges to.
"auto" is the default, ``SolveOptions(kinematics="auto")``: the model choice decides by held-out
prediction among no correction, the joint offsets and the DH correction; its error is against
the truth in the frames of what it chose (no correction: the DH frames).
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from handeye_cli.core.geometry import pose_rotvec_from_transform, transform_difference, transform_from_pose_rotvec
from handeye_cli.core.kinematics import (
    LINK_ERROR_MM,
    PerturbedArm,
    dh_delta_in_model_frames,
    dh_identifiability,
    dh_parameter_label,
    inverse_kinematics,
)
from handeye_cli.core.model import Observations
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline.joint_poses import read_joint_samples
from handeye_cli.pipeline.observe import DetectionPass, gather_observations
from handeye_cli.pipeline.simulate import SimulateOptions
from handeye_cli.pipeline.simulate_joints import ARM_PRESET, JointSessionOptions, simulate_joint_session
from handeye_cli.pipeline.solve import (
    SolveOptions,
    solve_observations,
    transform_in_corrected_frames,
    transform_in_model_frames,
)

Joints = dict[str, np.ndarray]


def drawn_arm(seed: int, link_error_mm: tuple[float, float]) -> PerturbedArm:
    """The perturbed arm of ``seed`` (the joint offsets do not depend on ``link_error_mm``)."""
    return PerturbedArm.drawn(ARM_PRESET, np.random.default_rng(seed), link_error_mm=link_error_mm)


def observations(cache: Path, setup: str, seed: int, poses: int, size: tuple[int, int], jobs: int,
                 link_error_mm: tuple[float, float]) -> tuple[dict[str, tuple[Observations, Joints]], np.ndarray,
                                                              tuple[float, float]]:
    """The perturbed and exact observations of one seed's session (rendered once) with their joint
    angles by image, the true transform (4, 4) and the mean robot pose error of the model (mm, deg)."""
    links = "" if link_error_mm == LINK_ERROR_MM else f"-links{link_error_mm[0]:g}-{link_error_mm[1]:g}"
    out = cache / f"{setup}-{poses}-{size[0]}x{size[1]}{links}-{seed}"
    arm = drawn_arm(seed, link_error_mm)
    if not (out / "ground_truth.yaml").is_file():
        simulate_joint_session(out, JointSessionOptions(setup=setup, n_poses=poses, seed=1000 + seed, image_size=size),
                               arm, jobs=jobs)
    truth = yaml.safe_load((out / "ground_truth.yaml").read_text())
    reported = read_robot_csv(out / "robot.csv")
    obs = gather_observations(out / "images", reported, load_board(out / "board.yaml"),
                              load_camera(out / "camera.yaml"), setup, DetectionPass(jobs=jobs))
    true_poses = np.array([transform_from_pose_rotvec(truth["gripper2base_true"][name]) for name in obs.images])
    exact = replace(obs, gripper2base=true_poses, pose_vectors=pose_rotvec_from_transform(true_poses))
    errors = np.array([transform_difference(g, t) for g, t in zip(obs.gripper2base, true_poses)])
    model_error = (float(np.mean(errors[:, 0]) * 1000), float(np.degrees(np.mean(errors[:, 1]))))
    samples = read_joint_samples(out / "robot.csv")
    assert samples.image_names is not None
    joints = dict(zip(samples.image_names, samples.q_rad))
    exact_joints: Joints = {}
    for name, pose in zip(obs.images, true_poses):  # the exact arm's angles for the same views
        q = inverse_kinematics(arm.nominal, pose, joints[name])
        assert q is not None, f"no exact-arm joint angles for {name}"
        exact_joints[name] = q
    return ({"exact": (exact, exact_joints), "perturbed": (obs, joints)}, np.array(truth["transform"]["matrix"]),
            model_error)


def dh_figures(setup: str, model: str, obs: Observations, joints: Joints, arm: PerturbedArm, truth: np.ndarray,
               plain: np.ndarray, seed: int) -> tuple[list[float], str, np.ndarray]:
    """The DH correction on one session: [without (DH frames) mm, deg, with mm, deg, pinned count, worst
    d/a miss mm], the log text and the truth in the DH-corrected frames (4, 4)."""
    nominal = arm.nominal
    used = arm if model == "perturbed" else PerturbedArm.exact(arm.preset)
    found = dh_identifiability(nominal)
    converged, base_error, tcp_error = dh_delta_in_model_frames(nominal, used.delta, found)
    frame = transform_in_corrected_frames(setup, truth, base_error, tcp_error)
    dh = solve_observations(obs, SolveOptions(seed=seed, kinematics="dh", robot_model=nominal, joint_angles_rad=joints))
    without_t, without_r = transform_difference(plain, frame)
    with_t, with_r = transform_difference(dh.transform, frame)
    labels = [dh_parameter_label(k) for k in found.estimated]
    pinned = sum(bool(dh.refinement[f"dh_{label}_pinned"]) for label in labels)
    misses = [abs(float(dh.refinement[f"dh_{dh_parameter_label(k)}_mm"]) - converged[k] * 1000.0)
              for k in found.estimated if dh_parameter_label(k).startswith(("d_", "a_"))]
    row = [without_t * 1000, float(np.degrees(without_r)), with_t * 1000, float(np.degrees(with_r)), float(pinned),
           float(max(misses))]
    return row, (f"DH: without {row[0]:.3f} mm {row[1]:.4f} deg, with {row[2]:.3f} mm {row[3]:.4f} deg "
                 f"({pinned}/{len(labels)} pinned, d/a off by at most {row[5]:.3f} mm);"), frame


def chosen_counts(chosen: list[str]) -> str:
    """``"dh 18, none 2"``: how often the model choice chose each correction."""
    kinds = sorted(set(chosen), key=lambda k: -chosen.count(k))
    return ", ".join(f"{k} {chosen.count(k)}" for k in kinds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--poses", type=int, default=35)
    ap.add_argument("--size", default="960x720")
    ap.add_argument("--setup", choices=("eye-in-hand", "eye-to-hand", "both"), default="eye-in-hand")
    ap.add_argument("--jobs", type=int, default=2, help="render and detection threads")
    ap.add_argument("--cache", type=Path, help="keep rendered sessions here (default: a temporary folder)")
    ap.add_argument("--link-error-mm", default="0.2,0.5", help="range of the d, a errors drawn, mm (0,0: none)")
    args = ap.parse_args()
    low, high = (float(v) for v in args.link_error_mm.split(","))
    size = SimulateOptions(image_size=tuple(int(v) for v in args.size.split("x"))).image_size
    cache = args.cache or Path(tempfile.mkdtemp(prefix="handeye-kinematics-"))
    cache.mkdir(parents=True, exist_ok=True)
    setups = ("eye-in-hand", "eye-to-hand") if args.setup == "both" else (args.setup,)
    rows: dict[tuple[str, str], list[list[float]]] = {}
    picks: dict[tuple[str, str], list[str]] = {}
    for setup in setups:
        for seed in range(args.seeds):
            by_model, truth, (model_mm, model_deg) = observations(cache, setup, seed, args.poses, size, args.jobs,
                                                                  (low, high))
            line = [f"{setup}, seed {seed:2d} (robot poses off {model_mm:.2f} mm {model_deg:.3f} deg):"]
            offsets = drawn_arm(seed, (low, high)).delta.theta_rad
            for model, (obs, joints) in by_model.items():
                nominal = PerturbedArm.exact(ARM_PRESET).nominal
                first, last = (float(offsets[0]), float(offsets[-1])) if model == "perturbed" else (0.0, 0.0)
                in_model = transform_in_model_frames(setup, nominal, truth, first, last)
                plain = solve_observations(obs, SolveOptions(seed=seed)).transform
                corrected = solve_observations(obs, SolveOptions(seed=seed, kinematics="joint-offsets",
                                                                 robot_model=nominal, joint_angles_rad=joints))
                errors = [transform_difference(plain, truth), transform_difference(plain, in_model),
                          transform_difference(corrected.transform, in_model)]
                off = [model_mm, model_deg] if model == "perturbed" else [0.0, 0.0]
                row = [v for dt, dr in errors for v in (dt * 1000, float(np.degrees(dr)))]
                true_deg = np.degrees(offsets[1:-1]) if model == "perturbed" else np.zeros(len(offsets) - 2)
                found = np.array([corrected.refinement[f"joint_offset_{k}_deg"] for k in range(2, len(offsets))])
                worst = float(np.max(np.abs(found - true_deg)))
                dh_row, dh_text, dh_frame = dh_figures(setup, model, obs, joints, drawn_arm(seed, (low, high)), truth,
                                                       plain, seed)
                # the default: the model choice decides (none, joint offsets, DH); its answer against the
                # truth in the frames of what it chose (none: the DH frames, as "without, DH frames")
                auto = solve_observations(obs, SolveOptions(seed=seed, kinematics="auto", robot_model=nominal,
                                                            joint_angles_rad=joints))
                chosen = str(auto.refinement.get("kinematics", "none"))
                frame = in_model if chosen == "joint-offsets" else dh_frame
                auto_t, auto_r = transform_difference(auto.transform, frame)
                picks.setdefault((setup, model), []).append(chosen)
                rows.setdefault((setup, model), []).append(row + off + [worst] + dh_row
                                                           + [auto_t * 1000, float(np.degrees(auto_r))])
                line.append(f"{model}: raw {row[0]:.3f} mm {row[1]:.4f} deg, without {row[2]:.3f} mm {row[3]:.4f} deg, "
                            f"with {row[4]:.3f} mm {row[5]:.4f} deg (offsets 2-5 off by at most {worst:.4f} deg); "
                            + dh_text + f" auto: {chosen}, {auto_t * 1000:.3f} mm {np.degrees(auto_r):.4f} deg;")
            print(" ".join(line), flush=True)
    print()
    print(f"{args.seeds} seeds, {args.poses} views, {size[0]}x{size[1]}, a {ARM_PRESET} with link errors of "
          f"{low:g}-{high:g} mm; solved from the robot poses without and with the joint-offset correction; "
          "median over seeds")
    print("| setup | model | raw error without correction: mm, deg | without correction: mm, deg "
          "| with joint offsets: mm, deg | robot pose error the model makes: mm, deg "
          "| worst joint offset error (joints 2-5): deg | without, DH frames: mm, deg | with DH: mm, deg "
          "| DH parameters pinned (of 16) | worst link error: mm | auto (the default): mm, deg | auto chose |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (setup, model), values in rows.items():
        med = np.median(np.array(values), axis=0)
        print(f"| {setup} | {model} | {med[0]:.4f}, {med[1]:.5f} | {med[2]:.4f}, {med[3]:.5f} "
              f"| {med[4]:.4f}, {med[5]:.5f} | {med[6]:.3f}, {med[7]:.4f} | {med[8]:.4f} "
              f"| {med[9]:.4f}, {med[10]:.5f} | {med[11]:.4f}, {med[12]:.5f} | {med[13]:.0f} | {med[14]:.4f} "
              f"| {med[15]:.4f}, {med[16]:.5f} | {chosen_counts(picks[setup, model])} |")
    print()
    for (setup, model), values in rows.items():  # how many times smaller the DH correction makes the error
        r = np.array(values)[:, [9, 10]] / np.array(values)[:, [11, 12]]
        print(f"{setup}, {model}: without / with DH, per seed: translation {r[:, 0].min():.2f}-{r[:, 0].max():.2f}x "
              f"(median {np.median(r[:, 0]):.2f}), rotation {r[:, 1].min():.2f}-{r[:, 1].max():.2f}x "
              f"(median {np.median(r[:, 1]):.2f})")


if __name__ == "__main__":
    main()
