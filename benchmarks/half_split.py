"""Half-split check of the stated 1-sigma on real sessions and on synthetic ones (issue 26).

    python benchmarks/half_split.py [--data ../shared/data] [--random 10] [--synthetic 10] [--sessions a,b]

For every session folder in ``--data`` the images are detected once; the images are
split into interleaved halves (even and odd in capture order) and ``--random`` further
random halves, and each half gets handeye's default solve (its own bad-pose search,
model choice and noise estimation). Two answers of one rig should differ by what their
stated covariances say: with ``d = X_a - X_b`` (translation in X's destination frame, m;
rotation ``rotvec(R_b^T R_a)`` about the camera axes, rad: the frames of
``transform_sigma``), ``M^2 = d^T (C_a + C_b)^-1 d`` follows chi-square with 6 degrees of
freedom when the covariances are honest. The session's factor is ``sqrt(M^2 / 6)``
(1 honest, > 1 optimistic, < 1 pessimistic; over several splits ``sqrt(mean M^2 / 6)``),
and ``z_k = d_k / sqrt((C_a + C_b)_kk)`` per axis. "before" is the covariance scaled by the
reduced chi-square only (handeye up to this change), "after" the stated one
(:mod:`handeye_cli.core.refine`: the variance factor also covers the images' own scatter).

The pipeline's result holds the 1-sigma per axis only; the full covariance is recomputed
here by :func:`handeye_cli.core.refine.refine_chain` from the solve's answer with its
model's intrinsics mode (it converges back to the same optimum); the table's
``match`` column is the largest relative difference of that covariance's 1-sigma from the
result's ``transform_sigma``.

``--synthetic K`` also runs K seeded white-noise sessions per setup (the simulator's rig,
16 poses, 0.1 px corners, 0.2 mm / 0.02 deg robot noise per axis: the model's own noise):
the factor of the full solve's error against the truth, sqrt(mean M^2 / 6) over the seeds,
and the even/odd factor, before and after; there the stated 1-sigma must stay honest.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from handeye_cli.core.budget import ErrorBudget, error_budget, mean_board_point_cam
from handeye_cli.core.errors import HandEyeError
from handeye_cli.core.geometry import rotvec_from_rotation
from handeye_cli.core.model import CalibrationResult, Detection, Observations
from handeye_cli.core.projection import project_camera_points
from handeye_cli.core.refine import RefineProblem, RefineSettings, image_noise_from_pnp, refine_chain
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.session import SessionPaths
from handeye_cli.pipeline.model_choice import MODELS
from handeye_cli.pipeline.observe import observe_session, subset_observations
from handeye_cli.pipeline.simulate import default_rig, simulate_poses
from handeye_cli.pipeline.solve import solve_observations
from handeye_cli.vision.detect import estimate_target2cam


@dataclass(frozen=True)
class Solved:
    """One solve with its covariance of X before and after the model (frames: module docstring)."""

    transform: np.ndarray
    before: np.ndarray
    after: np.ndarray
    match: float
    model: str
    variance_factor: float
    images_factor: float
    budget: ErrorBudget


def setup_of(session: Path) -> str:
    text = (session / "README.md").read_text().lower() if (session / "README.md").is_file() else ""
    return "eye-to-hand" if "eye-to-hand" in text.split("setup", 1)[-1][:80] else "eye-in-hand"


def diff6(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """(6,) ``X_a - X_b``: translation (m, destination frame), ``rotvec(R_b^T R_a)`` (rad)."""
    return np.r_[xa[:3, 3] - xb[:3, 3], rotvec_from_rotation(xb[:3, :3].T @ xa[:3, :3])]


def covariance(obs: Observations, result: CalibrationResult) -> Solved | None:
    """The full covariance of a pipeline result's X, or None where the closed form was kept."""
    if result.transform_sigma is None or result.closed_form is None:
        return None
    used = subset_observations(obs, [obs.images.index(name) for name in result.images_used])
    chosen = str(result.model_choice.get("chosen") or "file")
    mode = "focal" if "focal refined" in result.camera.source else MODELS[chosen][1]
    _, scale = image_noise_from_pnp(used.pnp_rms_px, [len(d.corner_ids) for d in used.detections])
    problem = RefineProblem(used.setup, used.gripper2base, [d.object_points for d in used.detections],
                            [d.image_points for d in used.detections], result.camera.camera_matrix,
                            result.camera.dist_coeffs, image_noise_scale=scale)
    r = result.refinement  # the noise levels the solve ended with, as its last refinement used them
    settings = RefineSettings(float(r["pixel_sigma_px"]), float(r["robot_sigma_mm"]) * 1e-3,
                              math.radians(float(r["robot_sigma_deg"])), refine_intrinsics=mode, estimate_noise=False,
                              compare_start=False)
    rr = refine_chain(problem, result.transform, result.target, settings)
    if rr.x_covariance is None:
        return None
    before = rr.x_covariance / rr.variance_factor * max(1.0, rr.chi2_reduced)
    match = float(np.max(np.abs(rr.x_sigma / result.transform_sigma - 1.0)))
    assert rr.x_covariance_robot is not None and rr.x_covariance_corners is not None
    point = mean_board_point_cam(used.target2cam, [d.object_points for d in used.detections])
    budget = error_budget(rr.x, rr.x_covariance_robot, rr.x_covariance_corners, point)
    return Solved(result.transform, before, rr.x_covariance, match, chosen, rr.variance_factor,
                  rr.images_variance_factor, budget)


def solve(obs: Observations, idx: list[int]) -> Solved | str:
    half = subset_observations(obs, idx)
    try:
        res = solve_observations(half)
    except HandEyeError as err:
        return str(err)
    return covariance(half, res) or "no covariance (the closed form was kept)"


def compare(a: Solved, b: Solved) -> dict[str, np.ndarray | float]:
    d = diff6(a.transform, b.transform)
    out: dict[str, np.ndarray | float] = {}
    for key in ("before", "after"):
        c = getattr(a, key) + getattr(b, key)
        out[f"m2_{key}"] = float(d @ np.linalg.solve(c, d))
        out[f"z_{key}"] = d / np.sqrt(np.diag(c))
    return out


def random_halves(n: int, count: int, rng: np.random.Generator) -> list[tuple[list[int], list[int]]]:
    even = frozenset(range(0, n, 2))
    seen = {even, frozenset(range(n)) - even}
    out: list[tuple[list[int], list[int]]] = []
    for _ in range(50 * count):
        if len(out) >= count:
            break
        a = frozenset(rng.choice(n, size=n // 2, replace=False).tolist())
        if a in seen:
            continue
        b = frozenset(range(n)) - a
        seen |= {a, b}
        out.append((sorted(a), sorted(b)))
    return out


def factor(m2: list[float]) -> float:
    return math.sqrt(float(np.mean(m2)) / 6.0) if m2 else float("nan")


def median(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.median(finite)) if finite else float("nan")


def fmt(v: float, p: int = 2) -> str:
    return "-" if not np.isfinite(v) else f"{v:.{p}f}"


def session_row(name: str, obs: Observations, n_random: int, seed: int) -> dict[str, object]:
    n = len(obs.images)
    failures: list[str] = []
    full = solve(obs, list(range(n)))
    even, odd = list(range(0, n, 2)), list(range(1, n, 2))
    row: dict[str, object] = {"session": name, "images": n, "failures": failures}
    if isinstance(full, Solved):
        row.update(full=full)
    a, b = solve(obs, even), solve(obs, odd)
    if isinstance(a, Solved) and isinstance(b, Solved):
        row["even_odd"] = compare(a, b)
        row["models"] = f"{a.model}/{b.model}"
        row["k2"] = f"{a.images_factor:.2f}/{b.images_factor:.2f}"
        row["match"] = max(a.match, b.match)
    else:
        failures += [f"even/odd: {h}" for h in (a, b) if isinstance(h, str)]
    m2b, m2a = [], []
    for ia, ib in random_halves(n, n_random, np.random.default_rng(seed)):
        ra, rb = solve(obs, ia), solve(obs, ib)
        if isinstance(ra, Solved) and isinstance(rb, Solved):
            c = compare(ra, rb)
            m2b.append(float(c["m2_before"]))
            m2a.append(float(c["m2_after"]))
        else:
            failures += [f"random {ia}: {h}" for h in (ra, rb) if isinstance(h, str)]
    row["random"] = (len(m2a), factor(m2b), factor(m2a))
    return row


def print_real(rows: list[dict[str, object]]) -> None:
    print("\n| session | images | models (halves) | k2_images (halves) | factor before | factor after | "
          "z after (tx ty tz rx ry rz) | random splits | factor before | factor after | match |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    eo_b, eo_a, r_b, r_a = [], [], [], []
    for r in rows:
        eo = r.get("even_odd")
        nr, fb, fa = r["random"]  # type: ignore[misc]
        if isinstance(eo, dict):
            eb, ea = math.sqrt(eo["m2_before"] / 6), math.sqrt(eo["m2_after"] / 6)
            eo_b.append(eb)
            eo_a.append(ea)
            z = " ".join(f"{v:+.1f}" for v in eo["z_after"])
            head = f"| {r['session']} | {r['images']} | {r['models']} | {r['k2']} | {eb:.2f} | {ea:.2f} | {z} "
            tail = f"| {fmt(r['match'], 4)} |"  # type: ignore[arg-type]
        else:
            head, tail = f"| {r['session']} | {r['images']} | - | - | - | - | - ", "| - |"
        r_b.append(fb)
        r_a.append(fa)
        print(f"{head}| {nr} | {fmt(fb)} | {fmt(fa)} {tail}")
    print(f"| **median over sessions** | | | | {fmt(median(eo_b))} | {fmt(median(eo_a))} | "
          f"| | {fmt(median(r_b))} | {fmt(median(r_a))} | |")
    for r in rows:
        full = r.get("full")
        if isinstance(full, Solved):
            sb, sa = np.sqrt(np.diag(full.before))[:3] * 1e3, np.sqrt(np.diag(full.after))[:3] * 1e3
            print(f"{r['session']}: all images ({full.model}): 1-sigma before {np.round(sb, 2).tolist()} mm, "
                  f"after {np.round(sa, 2).tolist()} mm (variance factor {full.variance_factor:.2f}, "
                  f"k2_images {full.images_factor:.2f})")
            b = full.budget
            print(f"  error budget at the board's mean distance ({np.linalg.norm(b.point_cam_m):.2f} m): "
                  f"{b.point_total_m * 1e3:.2f} mm (robot {b.point_total_robot_m * 1e3:.2f} mm, corners "
                  f"{b.point_total_corners_m * 1e3:.2f} mm). {b.advice}")
        for f in r["failures"]:  # type: ignore[attr-defined]
            print(f"{r['session']}: a half failed: {f}")


def synthetic_observations(setup: str, seed: int) -> tuple[Observations, np.ndarray]:
    rig = replace(default_rig(setup), robot_noise_mm=0.2, robot_noise_deg=0.02)
    rng = np.random.default_rng(7000 + seed)
    sim = simulate_poses(rig, 16, rng)
    pts = rig.board.corner_points()
    dets = []
    for k, target2cam in enumerate(sim.target2cam):
        uv = project_camera_points(pts @ target2cam[:3, :3].T + target2cam[:3, 3], rig.camera.camera_matrix,
                                   rig.camera.dist_coeffs)
        dets.append(Detection(f"{k:03d}.png", rig.camera.image_size, np.arange(len(pts)),
                              uv + rng.normal(scale=0.1, size=uv.shape), pts))
    poses = [estimate_target2cam(d, rig.camera) for d in dets]
    obs = Observations(setup, [d.image for d in dets], dets, sim.gripper2base_reported,
                       np.array([p for p, _ in poses]), [r for _, r in poses], rig.camera, {})
    return obs, rig.cam2hand


def print_synthetic(seeds: int) -> None:
    print(f"\n| synthetic white noise, {seeds} seeds | truth factor before | truth factor after | "
          "even/odd factor before | even/odd factor after | median k2_images |")
    print("|---|---|---|---|---|---|")
    for setup in ("eye-in-hand", "eye-to-hand"):
        tb, ta, eb, ea, k2 = [], [], [], [], []
        for seed in range(seeds):
            obs, truth = synthetic_observations(setup, seed)
            n = len(obs.images)
            full = solve(obs, list(range(n)))
            if isinstance(full, Solved):
                d = diff6(full.transform, truth)
                tb.append(float(d @ np.linalg.solve(full.before, d)))
                ta.append(float(d @ np.linalg.solve(full.after, d)))
                k2.append(full.images_factor)
            a, b = solve(obs, list(range(0, n, 2))), solve(obs, list(range(1, n, 2)))
            if isinstance(a, Solved) and isinstance(b, Solved):
                c = compare(a, b)
                eb.append(float(c["m2_before"]))
                ea.append(float(c["m2_after"]))
        print(f"| {setup} | {fmt(factor(tb))} (n={len(tb)}) | {fmt(factor(ta))} | {fmt(factor(eb))} (n={len(eb)}) | "
              f"{fmt(factor(ea))} | {fmt(float(np.median(k2)) if k2 else float('nan'))} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    ap.add_argument("--sessions", default="", help="comma-separated folder names (default: all)")
    ap.add_argument("--random", type=int, default=10, help="random half-splits besides even/odd")
    ap.add_argument("--synthetic", type=int, default=10, help="seeds of synthetic sessions per setup (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    print(f"commit {commit}; random splits {args.random}; synthetic seeds {args.synthetic}")
    wanted = [s for s in args.sessions.split(",") if s]
    sessions = sorted(p for p in args.data.iterdir() if (p / "robot.csv").is_file()) if args.data.is_dir() else []
    rows = []
    for path in sessions:
        if wanted and path.name not in wanted:
            continue
        t = time.perf_counter()
        obs = observe_session(SessionPaths(path / "images", path / "robot.csv"), load_board(path / "board.yaml"),
                              load_camera(path / "camera.yaml"), setup_of(path))
        rows.append(session_row(path.name, obs, args.random, args.seed))
        print(f"{path.name}: {time.perf_counter() - t:.0f} s", flush=True)
    if rows:
        print_real(rows)
    if args.synthetic:
        print_synthetic(args.synthetic)


if __name__ == "__main__":
    main()
