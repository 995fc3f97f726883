"""Planned capture: is the predicted 1-sigma the error the real solve makes, and does the plan beat a fixed pattern?

    python benchmarks/plan.py [--seeds 20] [--stations 17] [--distance 0.6] [--pixel-sigma 0.1]
                              [--robot-mm 0.1] [--robot-deg 0.01]

For each setup, the simulator's rig (``pipeline.simulate.default_rig``) with the TCP at a
start pose where the camera looks straight at the board centre from ``--distance`` metres.
``handeye plan``'s core (default constraints: 250 mm travel, 90 deg rotation, 45 deg tilt,
distance from the field of view, 10% fill, board wholly in view) plans ``--stations``
stations once; easy_handeye's automatic movements from the same start are the baseline
(``core.plan.easy_handeye_stations``: +-25 and +-12.5 deg about each TCP axis, and five
translations of 3-10 cm along the base axes). For every seed both sets are simulated with
the same noise (corners projected exactly plus Gaussian noise, robot poses perturbed per
axis in the TCP frame; corners outside the image are not seen, as a partial ChArUco view)
and solved by ``pipeline.solve.solve_observations`` (every image kept, the camera file's
intrinsics taken as exact, as the prediction assumes). Printed per setup:

* predicted vs observed: the RMS over axes of the predicted 1-sigma, and the RMS over
  seeds and axes of the error (translation mm in the destination frame, rotation deg
  about the source axes), and their ratio (1 = the prediction is right);
* planned vs pattern: the median over seeds of the error norm, and the ratio.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from handeye_cli.core import plan as cp
from handeye_cli.core.geometry import invert_transform, rotvec_from_rotation, transform_from_rotation_translation
from handeye_cli.pipeline.plan import simulate_observations
from handeye_cli.pipeline.simulate import PRINT_MARGIN_M, default_rig
from handeye_cli.pipeline.solve import SolveOptions, solve_observations

SOLVE = SolveOptions(keep_all=True, check_focal_length=False)


def rig_setup(setup: str, distance_m: float) -> cp.PlanSetup:
    rig = default_rig(setup)
    w, h = rig.board.size_m
    cam2target = transform_from_rotation_translation(np.eye(3), [w / 2, h / 2, -distance_m])
    anywhere = cp.PlanSetup(setup, np.eye(4), rig.cam2hand, rig.target2world, rig.board, rig.camera)
    start = anywhere.gripper2base(invert_transform(cam2target))
    return cp.PlanSetup(setup, start, rig.cam2hand, rig.target2world, rig.board, rig.camera)


def solve_errors(ps: cp.PlanSetup, stations: np.ndarray, noise: cp.PlanNoise, seeds: int) -> np.ndarray:
    """(seeds, 6): translation error (m) in the destination frame, rotation error (rad) about the source axes."""
    out = []
    for seed in range(seeds):
        obs = simulate_observations(ps, stations, noise, np.random.default_rng(1000 + seed))
        res = solve_observations(obs, SOLVE)
        out.append(np.r_[res.transform[:3, 3] - ps.cam2hand[:3, 3],
                         rotvec_from_rotation(ps.cam2hand[:3, :3].T @ res.transform[:3, :3])])
    return np.array(out)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(a) ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--stations", type=int, default=17)
    ap.add_argument("--distance", type=float, default=0.6, help="camera-board distance at the start, metres")
    ap.add_argument("--pixel-sigma", type=float, default=cp.DEFAULT_PIXEL_SIGMA, help="corner noise, px")
    ap.add_argument("--robot-mm", type=float, default=cp.DEFAULT_ROBOT_SIGMA_MM)
    ap.add_argument("--robot-deg", type=float, default=cp.DEFAULT_ROBOT_SIGMA_DEG)
    args = ap.parse_args()
    noise = cp.PlanNoise(args.pixel_sigma, args.robot_mm / 1000.0, math.radians(args.robot_deg))
    print(f"{args.seeds} seeds, {args.stations} stations, start {args.distance} m straight at the board, corners "
          f"{args.pixel_sigma} px, robot {args.robot_mm} mm / {args.robot_deg} deg per axis")
    for setup in ("eye-in-hand", "eye-to-hand"):
        ps = rig_setup(setup, args.distance)
        constraints = cp.PlanConstraints(
            distance_m=cp.default_distance_range(ps.board, ps.camera, border_m=PRINT_MARGIN_M), border_m=PRINT_MARGIN_M)
        t0 = time.perf_counter()
        candidates = cp.generate_candidates(ps, constraints, np.random.default_rng(0))
        plan = cp.plan_stations(ps, constraints, noise, candidates, args.stations)
        planning_s = time.perf_counter() - t0
        pattern = cp.easy_handeye_stations(ps.gripper2base_start)
        pattern_sigma = cp.predicted_sigma(ps, cp.station_information(ps, noise, ps.target2cam(pattern)).sum(0))
        in_view = int(cp.station_figures(ps, constraints, ps.target2cam(pattern)).in_view.sum())
        print(f"\n{setup}: planned in {planning_s:.1f} s ({len(candidates)} candidates of {candidates.tried} drawn); "
              f"easy_handeye's pattern has the board wholly in view at {in_view} of {len(pattern)} poses")
        errs = {"planned": solve_errors(ps, plan.gripper2base, noise, args.seeds),
                "easy_handeye": solve_errors(ps, pattern, noise, args.seeds)}
        print("  predicted 1-sigma vs observed RMS error (per axis, over seeds)")
        print(f"    {'':<13} {'translation mm':>34}   {'rotation deg':>34}")
        print(f"    {'':<13} {'predicted':>10} {'observed':>10} {'ratio':>6}      {'predicted':>10} {'observed':>10} "
              f"{'ratio':>6}")
        for name, sigma in (("planned", plan.sigma), ("easy_handeye", pattern_sigma)):
            e = errs[name]
            pt, ot = rms(sigma[:3]) * 1000, rms(e[:, :3]) * 1000
            pr, orr = math.degrees(rms(sigma[3:])), math.degrees(rms(e[:, 3:]))
            print(f"    {name:<13} {pt:10.4f} {ot:10.4f} {ot / pt:6.2f}      {pr:10.5f} {orr:10.5f} {orr / pr:6.2f}")
        print("  median error norm over seeds")
        med = {k: (np.median(np.linalg.norm(e[:, :3], axis=1)) * 1000,
                   math.degrees(np.median(np.linalg.norm(e[:, 3:], axis=1)))) for k, e in errs.items()}
        for name, (mt, mr) in med.items():
            print(f"    {name:<13} {mt:8.4f} mm  {mr:8.5f} deg")
        ratio_t = med["planned"][0] / med["easy_handeye"][0]
        ratio_r = med["planned"][1] / med["easy_handeye"][1]
        print(f"    planned / easy_handeye: translation {ratio_t:.2f}, rotation {ratio_r:.2f}")
        scores = " ".join(f"{s * 1000:.3f}" for s in plan.score_by_stations)
        print(f"  predicted score (mm, lever {plan.lever_m:.2f} m) after 3..{args.stations} stations: {scores}")


if __name__ == "__main__":
    main()
