"""How the refinement's answer depends on the weight of the board corners.

    python benchmarks/noise_weighting.py [--seeds 10] [--setup eye-in-hand] [--cache DIR]

The maximum-likelihood refinement depends only on the ratio of the robot pose noise to
the corner noise. This prints the median error against the truth on rendered sessions
(30 poses, 960x720, robot noise 0.1 mm / 0.01 deg) for the closed form, OpenCV's Park,
the default refinement (noise levels estimated from the data, each image weighted by
the noise of its own board-pose fit) and refinements with one corner noise for all
images, fixed at several levels, and the robot noise fixed at its true value.

The open question of the first session was why weighting the corners more than the
estimated ~0.036 px helped (0.092 -> 0.080 mm, 10 seeds). The answer: the rendered
images differ in corner noise by about 3x (0.018-0.06 px per image: contrast, blur,
board size in pixels), and one common level under-weights the clean ones. With each
image weighted by its own PnP residual the default is the best of the lot. Measured
(20 seeds, eye-in-hand, --cache shared with benchmarks/accuracy.py): default median
0.0746 mm (mean 0.0743); one level for all at 0.005 / 0.01 / 0.02 / 0.04 / 0.1 px:
means 0.0769 / 0.0773 / 0.0780 / 0.0813 / 0.0908 mm; OpenCV's Park mean 0.0785.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yaml

from handeye_cli.core.geometry import transform_difference
from handeye_cli.core.refine import RefineProblem, RefineSettings, refine_chain
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline.observe import gather_observations
from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session
from handeye_cli.pipeline.solve import SolveOptions, closed_form, solve_observations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--setup", default="eye-in-hand", choices=("eye-in-hand", "eye-to-hand"))
    ap.add_argument("--cache", type=Path, help="rendered sessions (shared with benchmarks/accuracy.py's --cache)")
    args = ap.parse_args()
    cache = args.cache or Path(tempfile.mkdtemp(prefix="handeye-weighting-"))
    rows: dict[str, list[float]] = {}
    for seed in range(args.seeds):
        path = cache / f"{args.setup}-30-960x720-{seed}"
        if not (path / "ground_truth.yaml").is_file():
            simulate_session(path, SimulateOptions(setup=args.setup, n_poses=30, seed=1000 + seed, image_size=(960,
                                                   720)))
        truth = np.array(yaml.safe_load((path / "ground_truth.yaml").read_text())["transform"]["matrix"])
        obs = gather_observations(path / "images", read_robot_csv(path / "robot.csv"), load_board(path / "board.yaml"),
                                  load_camera(path / "camera.yaml"), args.setup)
        x0, t0, _ = closed_form("daniilidis", obs.hand2world, obs.target2cam)
        xp, _, _ = closed_form("park", obs.hand2world, obs.target2cam)
        rows.setdefault("closed form", []).append(transform_difference(x0, truth)[0])
        rows.setdefault("park", []).append(transform_difference(xp, truth)[0])
        res = solve_observations(obs, SolveOptions(keep_all=True, check_focal_length=False))
        rows.setdefault("default (estimated noise)", []).append(transform_difference(res.transform, truth)[0])
        problem = RefineProblem(args.setup, obs.gripper2base, [d.object_points for d in obs.detections],
                                [d.image_points for d in obs.detections], obs.camera.camera_matrix,
                                obs.camera.dist_coeffs)
        for sigma_px in (0.005, 0.01, 0.02, 0.04, 0.1):
            r = refine_chain(problem, x0, t0, RefineSettings(sigma_px, 1e-4, np.deg2rad(0.01), estimate_noise=False))
            rows.setdefault(f"corners {sigma_px} px, robot true", []).append(transform_difference(r.x, truth)[0])
    print(f"{args.setup}, {args.seeds} seeds: translation error against the truth, mm")
    for name, errs in rows.items():
        print(f"  {name:<32} median {1000 * np.median(errs):.4f}  mean {1000 * np.mean(errs):.4f}")


if __name__ == "__main__":
    main()
