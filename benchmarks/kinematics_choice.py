"""The kinematic model choice (``SolveOptions(kinematics="auto")``) on twin sessions (issue 30).

    python benchmarks/kinematics_choice.py [--seeds 3] [--poses 20] [--size 640x480] [--cache DIR]

Joint-space twin sessions of a UR5e (:mod:`handeye_cli.pipeline.simulate_joints`; views seed
1000 + seed, the arm drawn with ``default_rng(seed)``), for both setups and three arms: ``exact``
(the nominal model), ``offsets`` (joint zero offsets 0.05-0.1 deg, no link errors) and ``links``
(offsets and every ``d``, ``a`` 0.2-0.5 mm off: the issue's twin). Each is solved with
``kinematics=None`` and ``"auto"``; printed per session: the correction chosen by the solve
(approximate folds, exact ones for close calls) and by every fold solved
(``kinematics_choice_step(..., exact=True)``), the held-out RMS of no correction and of the
joint offsets and of the DH correction (px), the cam2gripper / cam2base error without and with
auto (mm, deg; both against the truth in the frames of what auto chose: those of the controller's
joint angles, or for the DH correction its corrected frames), the comparison's own seconds and the
median of 3 solves of each (s).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import yaml

from handeye_cli.core.geometry import transform_difference
from handeye_cli.core.kinematics import PerturbedArm, dh_delta_in_model_frames, dh_identifiability
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline import model_choice, solve
from handeye_cli.pipeline.closed_form import closed_form
from handeye_cli.pipeline.joint_poses import read_joint_samples
from handeye_cli.pipeline.observe import DetectionPass, gather_observations
from handeye_cli.pipeline.simulate_joints import JointSessionOptions, simulate_joint_session
from handeye_cli.pipeline.solve import (
    SolveOptions,
    solve_observations,
    transform_in_corrected_frames,
    transform_in_model_frames,
)


def arm_of(kind: str, seed: int) -> PerturbedArm:
    if kind == "exact":
        return PerturbedArm.exact("ur5e")
    rng = np.random.default_rng(seed)
    return PerturbedArm.drawn("ur5e", rng) if kind == "links" else PerturbedArm.drawn("ur5e", rng,
                                                                                      link_error_mm=(0.0, 0.0))


def timed(obs, options: SolveOptions):  # type: ignore[no-untyped-def]
    times, result = [], None
    for _ in range(3):
        start = time.perf_counter()
        result = solve_observations(obs, options)
        times.append(time.perf_counter() - start)
    return result, float(np.median(times))


def exact_choice(obs, options: SolveOptions, intrinsics: str) -> str:  # type: ignore[no-untyped-def]
    """The kinematic pick with every fold solved, from the intrinsics the solve chose."""
    opts = model_choice.options_for("file", options)
    x0, target0, _ = closed_form("daniilidis", obs.hand2world, obs.target2cam)
    default = solve.refine_step(obs, x0, target0, opts)  # type: ignore[arg-type]
    refined = default if intrinsics == "file" else None
    _, _, choice, _ = solve.kinematics_choice_step(obs, x0, target0, opts, refined, intrinsics,  # type: ignore[arg-type]
                                                   default, exact=True)
    return choice.chosen if choice else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/kinematics_choice"))
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    print("| setup | arm | seed | auto picks | solved folds pick | held out: none, joint-offsets, dh px "
          "| error without: mm, deg | error auto: mm, deg | comparison s | solve s: None, auto |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for setup in ("eye-in-hand", "eye-to-hand"):
        for kind in ("exact", "offsets", "links"):
            for seed in range(args.seeds):
                arm = arm_of(kind, seed)
                folder = args.cache / f"{setup}_{kind}_{seed}_{args.poses}_{args.size}"
                if not folder.exists():
                    views = JointSessionOptions(setup=setup, n_poses=args.poses, seed=1000 + seed,
                                                image_size=(width, height))
                    simulate_joint_session(folder, views, arm, jobs=2)
                obs = gather_observations(folder / "images", read_robot_csv(folder / "robot.csv"),
                                          load_board(folder / "board.yaml"), load_camera(folder / "camera.yaml"),
                                          setup, DetectionPass(jobs=2))
                samples = read_joint_samples(folder / "robot.csv")
                joints = dict(zip(samples.image_names or [], samples.q_rad))
                truth = np.array(yaml.safe_load((folder / "ground_truth.yaml").read_text())["transform"]["matrix"])
                offsets = arm.delta.theta_rad
                in_model = transform_in_model_frames(setup, arm.nominal, truth, float(offsets[0]), float(offsets[-1]))
                _, base_error, tcp_error = dh_delta_in_model_frames(arm.nominal, arm.delta,
                                                                    dh_identifiability(arm.nominal))
                in_dh = transform_in_corrected_frames(setup, truth, base_error, tcp_error)
                plain_opts = SolveOptions(robot_model=arm.nominal, joint_angles_rad=joints)
                plain, plain_s = timed(obs, plain_opts)
                auto, auto_s = timed(obs, SolveOptions(kinematics="auto", robot_model=arm.nominal,
                                                       joint_angles_rad=joints))
                block = auto.model_choice.get("kinematics", {})
                rms = block.get("held_out_rms_px", {})
                note = next((n for n in auto.notes if n.startswith("kinematic correction chosen")), "")
                seconds = note.split(" s): ")[0].rsplit(", ", 1)[-1] if note else "-"
                errors = []
                frame = in_dh if block.get("chosen") == "dh" else in_model  # the frames of what auto chose
                for result in (plain, auto):
                    dt, dr = transform_difference(result.transform, frame)
                    errors.append(f"{dt * 1000:.4f}, {np.degrees(dr):.5f}")
                solved = exact_choice(obs, plain_opts, str(plain.model_choice.get("chosen", "file")))
                print(f"| {setup} | {kind} | {seed} | {block.get('chosen', '-')} | {solved} "
                      f"| {rms.get('none', float('nan')):.4f}, {rms.get('joint-offsets', float('nan')):.4f}, "
                      f"{rms.get('dh', float('nan')):.4f} "
                      f"| {errors[0]} | {errors[1]} | {seconds} | {plain_s:.2f}, {auto_s:.2f} |", flush=True)


if __name__ == "__main__":
    main()
