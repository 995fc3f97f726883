"""Accuracy of ``handeye solve`` against OpenCV's hand-eye methods on rendered sessions.

    python benchmarks/accuracy.py [--seeds 20] [--poses 30] [--size 960x720] [--images both] [--cache DIR]

For every seed and setup a session is rendered with ``handeye simulate`` (robot noise
0.1 mm / 0.01 deg per axis) and the board detected once. Two kinds of images:

* default: ``handeye simulate``'s defaults (blur 0.6 px, sensor noise 2 grey levels),
  corners with about 0.04 px of noise, cleaner than any real session we have;
* real-like: blur 1.0 px, sensor noise 8 grey levels, about 0.085 px, the level of the
  cleanest real session in ../shared/data (see ``handeye_cli.pipeline.simulate.ImageQuality``).

Three conditions use those detections:

* clean: as rendered, true intrinsics;
* intrinsics 0.1% off: fx and fy in the camera file 0.1% too large;
* bad poses: 2 of the robot poses wrong by 4-8 mm and 1.5-3 degrees.

Every method sees the same detections. OpenCV's methods get all images (they have no
outlier handling); ``handeye`` is the default solve (bad-pose search, refinement with
noise levels estimated from the data). The table gives the median over seeds of the
translation (mm) and rotation (deg) error against the truth, the ratio of handeye to
the best OpenCV method in the same run, and the ratio of the errors handeye states
(1-sigma) to those observed (RMS over seeds, per axis).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import SolveError
from handeye_cli.core.geometry import rotvec_from_rotation, transform_difference, transform_from_pose_rotvec
from handeye_cli.core.model import Observations
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline.observe import gather_observations, replace_camera
from handeye_cli.pipeline.simulate import REAL_LIKE, ImageQuality, SimulateOptions, simulate_session
from handeye_cli.pipeline.solve import SolveOptions, closed_form, solve_observations
from handeye_cli.vision.opencv_methods import METHODS

OPENCV = [m for m in METHODS if m != "opencv-daniilidis"] + ["opencv-daniilidis"]


QUALITY = {"default": ImageQuality(), "real-like": REAL_LIKE}


def session(cache: Path, setup: str, seed: int, poses: int, size: tuple[int, int], images: str) -> Path:
    suffix = "" if images == "default" else f"-{images}"
    out = cache / f"{setup}-{poses}-{size[0]}x{size[1]}-{seed}{suffix}"
    if not (out / "ground_truth.yaml").is_file():
        simulate_session(out, SimulateOptions(setup=setup, n_poses=poses, seed=1000 + seed, image_size=size,
                                              quality=QUALITY[images]))
    return out


def conditions(obs: Observations, rng: np.random.Generator) -> dict[str, Observations]:
    cam = obs.camera
    k = cam.camera_matrix.copy()
    k[0, 0] *= 1.001
    k[1, 1] *= 1.001
    off = replace_camera(obs, CameraIntrinsics(k, cam.dist_coeffs, cam.image_size, "file"))
    g = obs.gripper2base.copy()
    for idx in rng.choice(len(g), size=2, replace=False):
        mm, deg = rng.uniform(4.0, 8.0), rng.uniform(1.5, 3.0)
        at, ar = rng.normal(size=3), rng.normal(size=3)
        delta = np.r_[at / np.linalg.norm(at) * mm * 1e-3, ar / np.linalg.norm(ar) * np.deg2rad(deg)]
        g[idx] = g[idx] @ transform_from_pose_rotvec(delta)
    return {"clean": obs, "intrinsics 0.1% off": off, "2 bad poses of N": replace(obs, gripper2base=g)}


def errors(x: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    dt, dr = transform_difference(x, truth)
    return dt * 1000.0, float(np.rad2deg(dr))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--images", choices=("default", "real-like", "both"), default="both")
    ap.add_argument("--poses", type=int, default=30)
    ap.add_argument("--size", default="960x720")
    ap.add_argument("--cache", type=Path, help="keep rendered sessions here (default: a temporary folder)")
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    cache = args.cache or Path(tempfile.mkdtemp(prefix="handeye-accuracy-"))
    cache.mkdir(parents=True, exist_ok=True)
    methods = ["handeye", "handeye closed form"] + OPENCV
    # results[setup][condition][method] -> list of (t_mm, r_deg)
    results: dict = {}
    sigma_check: dict = {}
    times: dict = {}
    kinds = ("default", "real-like") if args.images == "both" else (args.images,)
    for images, setup in [(i, s) for i in kinds for s in ("eye-in-hand", "eye-to-hand")]:
        for seed in range(args.seeds):
            path = session(cache, setup, seed, args.poses, size, images)
            truth = np.array(yaml.safe_load((path / "ground_truth.yaml").read_text())["transform"]["matrix"])
            obs = gather_observations(
                path / "images",
                read_robot_csv(path / "robot.csv"),
                load_board(path / "board.yaml"),
                load_camera(path / "camera.yaml"),
                setup,
            )
            for cond, o in conditions(obs, np.random.default_rng(seed)).items():
                bucket = results.setdefault(f"{images} images, {setup}", {}).setdefault(cond, {m: [] for m in methods})
                t0 = time.perf_counter()
                res = solve_observations(o, SolveOptions(seed=seed))
                times.setdefault("handeye", []).append(time.perf_counter() - t0)
                bucket["handeye"].append(errors(res.transform, truth))
                if res.closed_form is not None:
                    bucket["handeye closed form"].append(errors(res.closed_form[0], truth))
                if res.transform_sigma is not None:
                    # per-axis error against the stated sigma: translation in the destination
                    # frame, rotation about the source frame's axes (docs/conventions.md)
                    rot_err = rotvec_from_rotation(res.transform[:3, :3].T @ truth[:3, :3])
                    sigma_check.setdefault((f"{images} images, {setup}", cond), []).append(
                        (np.r_[truth[:3, 3] - res.transform[:3, 3], rot_err], res.transform_sigma)
                    )
                for m in OPENCV:
                    t0 = time.perf_counter()
                    try:
                        x, _, _ = closed_form(m, o.hand2world, o.target2cam)
                    except SolveError:  # counted as a miss: an infinite error
                        bucket[m].append((np.inf, np.inf))
                        continue
                    times.setdefault(m, []).append(time.perf_counter() - t0)
                    bucket[m].append(errors(x, truth))
            print(f"  {images} images, {setup}, seed {seed} done", flush=True)
    print()
    print(f"accuracy over {args.seeds} seeds, {args.poses} poses, {size[0]}x{size[1]}, robot noise 0.1 mm / 0.01 deg")
    print("median translation error mm / rotation error deg; ratio = handeye / best OpenCV method (same run)")
    for setup, conds in results.items():
        for cond, per in conds.items():
            med = {m: (np.median([e[0] for e in v]), np.median([e[1] for e in v])) for m, v in per.items() if v}
            best_t = min(med[m][0] for m in OPENCV)
            best_r = min(med[m][1] for m in OPENCV)
            best_t_name = min(OPENCV, key=lambda m: med[m][0])
            best_r_name = min(OPENCV, key=lambda m: med[m][1])
            print(f"\n{setup}, {cond}:")
            for m in methods:
                if m in med:
                    print(f"  {m:<22} {med[m][0]:8.4f} mm {med[m][1]:8.5f} deg")
            print(
                f"  ratio translation {med['handeye'][0] / best_t:.2f} (best OpenCV: {best_t_name}), "
                f"rotation {med['handeye'][1] / best_r:.2f} (best OpenCV: {best_r_name})"
            )
            # paired: in how many seeds handeye beats that method on the same detections
            wins_t = sum(h[0] < o[0] for h, o in zip(per["handeye"], per[best_t_name]))
            wins_r = sum(h[1] < o[1] for h, o in zip(per["handeye"], per[best_r_name]))
            print(
                f"  seeds where handeye is closer to the truth: translation {wins_t}/{len(per['handeye'])} "
                f"(vs {best_t_name}), rotation {wins_r}/{len(per['handeye'])} (vs {best_r_name})"
            )
            rows = sigma_check.get((setup, cond), [])
            if rows:
                err = np.array([r[0] for r in rows])
                sig = np.array([r[1] for r in rows])
                obs_t = np.sqrt(np.mean(err[:, :3] ** 2))
                st_t = np.sqrt(np.mean(sig[:, :3] ** 2))
                obs_r = np.sqrt(np.mean(err[:, 3:] ** 2))
                st_r = np.sqrt(np.mean(sig[:, 3:] ** 2))
                print(
                    f"  stated / observed 1-sigma: translation {st_t * 1000:.4f} / {obs_t * 1000:.4f} mm "
                    f"(ratio {st_t / obs_t:.2f}), rotation {np.rad2deg(st_r):.5f} / {np.rad2deg(obs_r):.5f} deg "
                    f"(ratio {st_r / obs_r:.2f})"
                )
    print(
        "\nsolve time per session (ms, median): "
        + ", ".join(f"{m} {1000 * np.median(v):.1f}" for m, v in times.items())
    )


if __name__ == "__main__":
    main()
