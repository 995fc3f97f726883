"""How close ``handeye solve`` comes to the statistical limit, and how far below OpenCV that limit lies.

    python benchmarks/statistical_limit.py [--seeds 60] [--pixel-sigma 0.04] [--robot-mm 0.1] [--robot-deg 0.01]

No rendering: the simulator's rig and poses, corners projected exactly with OpenCV's
model plus white Gaussian noise of ``--pixel-sigma`` px per coordinate, robot poses
with the simulator's noise (per axis, in the TCP frame). The noise model of the
refinement is then exactly true, so the covariance it states at the truth is the
Cramer-Rao bound: no unbiased estimator has a smaller error on average. Printed per
setup, over the seeds:

* the RMS of the error norm of every method, and the bound (the RMS of the norm of the
  stated per-axis 1-sigma);
* ``limit / best OpenCV``: the smallest ratio to the best OpenCV method that any
  estimator can reach on average (RMS), and the median-error ratio handeye reached.

The accuracy target of issue 3 (translation <= 0.7 x the best OpenCV method) is only
reachable where that limit lies below 0.7; it moves with the noise levels (try
``--pixel-sigma 0.1`` or ``--robot-deg 0.03``).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from handeye_cli.core.errors import SolveError
from handeye_cli.core.geometry import transform_difference
from handeye_cli.core.model import Detection, Observations
from handeye_cli.core.projection import project_camera_points
from handeye_cli.pipeline.simulate import default_camera, default_rig, simulate_poses
from handeye_cli.pipeline.solve import SolveOptions, closed_form, solve_observations
from handeye_cli.vision.detect import estimate_target2cam
from handeye_cli.vision.opencv_methods import METHODS


def observations(setup: str, seed: int, args: argparse.Namespace) -> tuple[Observations, np.ndarray]:
    rig = default_rig(setup, camera=default_camera((960, 720)))
    rig = replace(rig, robot_noise_mm=args.robot_mm, robot_noise_deg=args.robot_deg)
    rng = np.random.default_rng(5000 + seed)
    sim = simulate_poses(rig, args.poses, rng)
    pts = rig.board.corner_points()
    dets, poses = [], []
    for k, target2cam in enumerate(sim.target2cam):
        pc = pts @ target2cam[:3, :3].T + target2cam[:3, 3]
        uv = project_camera_points(pc, rig.camera.camera_matrix, rig.camera.dist_coeffs)
        det = Detection(
            f"{k:03d}.png", (960, 720), np.arange(len(pts)), uv + rng.normal(scale=args.pixel_sigma, size=uv.shape), pts
        )
        dets.append(det)
        poses.append(estimate_target2cam(det, rig.camera))
    obs = Observations(
        setup,
        [d.image for d in dets],
        dets,
        sim.gripper2base_reported,
        np.array([p for p, _ in poses]),
        [r for _, r in poses],
        rig.camera,
        {},
    )
    return obs, rig.cam2hand


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=60)
    ap.add_argument("--poses", type=int, default=30)
    ap.add_argument("--pixel-sigma", type=float, default=0.04, help="corner noise, px per coordinate")
    ap.add_argument("--robot-mm", type=float, default=0.1)
    ap.add_argument("--robot-deg", type=float, default=0.01)
    args = ap.parse_args()
    print(
        f"{args.seeds} seeds, {args.poses} poses, 960x720, corners {args.pixel_sigma} px, "
        f"robot {args.robot_mm} mm / {args.robot_deg} deg per axis"
    )
    for setup in ("eye-in-hand", "eye-to-hand"):
        errs: dict[str, list[tuple[float, float]]] = {}
        bound = []
        for seed in range(args.seeds):
            obs, truth = observations(setup, seed, args)
            res = solve_observations(obs, SolveOptions(keep_all=True, check_focal_length=False))
            errs.setdefault("handeye", []).append(transform_difference(res.transform, truth))
            bound.append((np.linalg.norm(res.transform_sigma[:3]), np.linalg.norm(res.transform_sigma[3:])))
            for m in METHODS:
                try:
                    errs.setdefault(m, []).append(
                        transform_difference(closed_form(m, obs.hand2world, obs.target2cam)[0], truth)
                    )
                except SolveError:
                    errs.setdefault(m, []).append((np.inf, np.inf))
        rms = {m: np.sqrt(np.mean(np.array(v) ** 2, axis=0)) for m, v in errs.items()}
        med = {m: np.median(np.array(v), axis=0) for m, v in errs.items()}
        limit = np.sqrt(np.mean(np.array(bound) ** 2, axis=0))
        print(f"\n{setup}: RMS of the error norm (median in brackets)")
        for m in errs:
            print(
                f"  {m:<18} {1000 * rms[m][0]:7.4f} mm ({1000 * med[m][0]:.4f})  "
                f"{np.rad2deg(rms[m][1]):8.5f} deg ({np.rad2deg(med[m][1]):.5f})"
            )
        print(f"  {'Cramer-Rao bound':<18} {1000 * limit[0]:7.4f} mm           {np.rad2deg(limit[1]):8.5f} deg")
        best_t = min(METHODS, key=lambda m: rms[m][0])
        best_r = min(METHODS, key=lambda m: rms[m][1])
        print(
            f"  limit / best OpenCV (RMS): translation {limit[0] / rms[best_t][0]:.2f} ({best_t}), "
            f"rotation {limit[1] / rms[best_r][1]:.2f} ({best_r})"
        )
        best_t = min(METHODS, key=lambda m: med[m][0])
        best_r = min(METHODS, key=lambda m: med[m][1])
        print(
            f"  handeye / best OpenCV (median): translation {med['handeye'][0] / med[best_t][0]:.2f} ({best_t}), "
            f"rotation {med['handeye'][1] / med[best_r][1]:.2f} ({best_r})"
        )


if __name__ == "__main__":
    main()
