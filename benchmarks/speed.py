"""Wall time and peak memory of ``handeye solve`` against a plain OpenCV script, same files, same run.

    python benchmarks/speed.py [--sizes 20,50,300,1000] [--image-size 640x480] [--repeat 3]
                               [--keep DIR] [--record]

For each size a session is rendered with ``handeye simulate`` (once; reused from
``--keep DIR``), then both are timed as fresh processes (imports included), best of
``--repeat``, with the peak resident memory of each process: ``handeye solve`` (all
cores, refinement and checks included) and a single-process script doing OpenCV's
detection, PnP and ``calibrateHandEye``. Prints the ratio handeye / OpenCV per size
(issue 28's targets: <= 1.0 at 20 and 50 images, 0.8 at 300, 0.5 at 1000), and the floor
(:data:`FLOOR_SCRIPT`: the interpreter and the libraries handeye's command line needs,
loaded and nothing done) as a fraction of the script: no solve can be faster than it;
and the second floor (:data:`ONE_REFINEMENT`: ``handeye solve`` with one refinement of the
default model, no bad-pose search, no model choice, no focal check), the cost of the
refinement the accuracy needs on top of handeye's own detection, PnP, checks and files;
and the third (:data:`NO_SOLVE_SCRIPT`: what ``handeye solve`` does before it solves, its
modules loaded, the images read and detected, the board poses found), what is left of the
script's time for the solve.
The package's bytecode is written first (:func:`compile_package`). ``--record`` appends
the table to benchmarks/RESULTS.md with the commit and the command.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

OPENCV_SCRIPT = r'''
import sys, csv, cv2, numpy as np
from pathlib import Path
session = Path(sys.argv[1])
board = cv2.aruco.CharucoBoard((10, 7), 0.030, 0.022, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100))
detector = cv2.aruco.CharucoDetector(board)
fs = cv2.FileStorage(str(session / "camera.yaml"), cv2.FILE_STORAGE_READ)
K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
R_g2b, t_g2b, R_t2c, t_t2c = [], [], [], []
for row in csv.DictReader(open(session / "robot.csv")):
    img = cv2.imread(str(session / "images" / row["image"]), cv2.IMREAD_GRAYSCALE)
    corners, ids, _, _ = detector.detectBoard(img)
    if ids is None or len(ids) < 6:
        continue
    obj, imgp = board.matchImagePoints(corners, ids)
    ok, rvec, tvec = cv2.solvePnP(obj, imgp, K, dist)
    if not ok:
        continue
    R_t2c.append(cv2.Rodrigues(rvec)[0]); t_t2c.append(tvec)
    R_g2b.append(cv2.Rodrigues(np.array([float(row[k]) for k in ("rx", "ry", "rz")]))[0])
    t_g2b.append(np.array([float(row[k]) for k in ("x", "y", "z")]))
R, t = cv2.calibrateHandEye(R_g2b, t_g2b, R_t2c, t_t2c, method=cv2.CALIB_HAND_EYE_DANIILIDIS)
print(t.ravel())
'''


#: What no ``handeye solve`` can go below: the interpreter and the libraries its command line
#: needs (numpy, cv2, click, yaml) loaded, nothing done with them. (Until 4d073fa the floor
#: was this and OpenCV's default ChArUco detection in a thread per core; handeye's own marker
#: search is faster than that, so it was no longer a bound.)
FLOOR_SCRIPT = r'''
import cv2, click, numpy, yaml
'''


#: The third floor: ``handeye solve`` with no solve. Everything a folder solve loads (the
#: command line, the solver's modules), the session opened and every image read, detected and
#: its board pose found (PnP), as ``handeye solve`` does before it solves; no closed form, no
#: refinement, no checks, no result file; the process ends as the command's does (os._exit).
NO_SOLVE_SCRIPT = r'''
import gc, os, sys
gc.disable()  # as handeye's process runs (app/cli.py: run)
import handeye_cli.app.cli  # first: it sets one BLAS thread before numpy loads, as handeye does
import handeye_cli.app.solve, handeye_cli.pipeline.calibrate
from handeye_cli.io.camera_file import load_camera
from handeye_cli.pipeline.session_input import SessionInput, open_session
with open_session(SessionInput.of(sys.argv[1])) as opened:
    camera = load_camera(opened.paths.camera_file) if opened.paths.camera_file else None
    obs = opened.observe(camera, opened.setup or "eye-in-hand", None, None)
print(len(obs.gripper2base))
sys.stdout.flush()
os._exit(0)
'''


#: The second floor: ``handeye solve`` options that leave one refinement of the default model
#: (the camera file's intrinsics): no bad-pose search (``--keep-all``), no model choice and no
#: focal check (``--fixed-intrinsics``); the convention checks, PnP and the result file stay.
ONE_REFINEMENT = ("--keep-all", "--fixed-intrinsics")


#: Runs a command and prints its wall time and the peak RSS of its process tree (children).
MEASURE = r'''
import json, resource, subprocess, sys, time
start = time.perf_counter()
proc = subprocess.run(sys.argv[1:], capture_output=True, text=True)
elapsed = time.perf_counter() - start
peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
fig = {"seconds": elapsed, "peak_mb": peak_kb / 1024.0, "rc": proc.returncode, "stderr": proc.stderr[-2000:]}
print(json.dumps(fig))
'''


def measured(cmd: list[str]) -> tuple[float, float]:
    """(wall seconds, peak MB) of ``cmd`` run in a fresh measuring process."""
    out = subprocess.run([sys.executable, "-c", MEASURE, *cmd], capture_output=True, text=True, check=True)
    fig = json.loads(out.stdout.strip().splitlines()[-1])
    if fig["rc"] != 0:
        raise SystemExit(f"{' '.join(cmd[:3])} failed:\n{fig['stderr']}")
    return fig["seconds"], fig["peak_mb"]


def session_for(handeye: str, folder: Path, n: int, size: str) -> Path:
    session = folder / f"{n}-{size}"
    if not (session / "robot.csv").is_file():
        subprocess.run([handeye, "simulate", str(session), "--poses", str(n), "--image-size", size, "--seed", "7"],
                       check=True, capture_output=True)
    return session


def compile_package() -> None:
    """Write the package's bytecode (``__pycache__``), as ``pip install`` does for an installed copy.

    With ``PYTHONDONTWRITEBYTECODE`` set (this machine sets it) an editable checkout is
    compiled from source on every run, ~0.2 s for the solve's 60 modules, while the
    script's cv2 and numpy load their installed bytecode; Python reads existing bytecode
    whatever that variable says.
    """
    import compileall

    import handeye_cli

    compileall.compile_dir(str(Path(handeye_cli.__file__).parent), quiet=1)


def commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="20,50,300,1000", help="numbers of images, comma-separated")
    ap.add_argument("--image-size", default="640x480")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", type=Path, help="reuse/keep the rendered sessions in this folder")
    ap.add_argument("--record", action="store_true", help="append the table to benchmarks/RESULTS.md")
    args = ap.parse_args()
    handeye = shutil.which("handeye") or str(Path(sys.executable).with_name("handeye"))
    folder = args.keep or Path(tempfile.mkdtemp(prefix="handeye-speed-"))
    folder.mkdir(parents=True, exist_ok=True)
    script = Path(tempfile.mkdtemp()) / "opencv_handeye.py"
    script.write_text(OPENCV_SCRIPT)
    floor_script = script.with_name("floor.py")
    floor_script.write_text(FLOOR_SCRIPT)
    no_solve_script = script.with_name("no_solve.py")
    no_solve_script.write_text(NO_SOLVE_SCRIPT)
    out = Path(tempfile.mkdtemp()) / "r.yaml"
    compile_package()
    rows = []
    for n in (int(v) for v in args.sizes.split(",")):
        session = session_for(handeye, folder, n, args.image_size)
        ours, cv, floor, once, no_solve = [], [], [], [], []
        for _ in range(args.repeat):
            cv.append(measured([sys.executable, str(script), str(session)]))
            ours.append(measured([handeye, "solve", str(session), "-o", str(out)]))
            floor.append(measured([sys.executable, str(floor_script), str(session)]))
            once.append(measured([handeye, "solve", str(session), "-o", str(out), *ONE_REFINEMENT]))
            no_solve.append(measured([sys.executable, str(no_solve_script), str(session)]))
        t_ours, t_cv, t_floor = min(t for t, _ in ours), min(t for t, _ in cv), min(t for t, _ in floor)
        t_once, t_none = min(t for t, _ in once), min(t for t, _ in no_solve)
        m_ours, m_cv = max(m for _, m in ours), max(m for _, m in cv)
        rows.append((n, t_ours, t_cv, m_ours, m_cv, t_floor, t_once, t_none))
        print(f"{n:6d} images {args.image_size}: handeye {t_ours:7.2f} s {m_ours:7.0f} MB | OpenCV script "
              f"{t_cv:7.2f} s {m_cv:7.0f} MB | ratio {t_ours / t_cv:.2f} | floor {t_floor:.2f} s, "
              f"{t_floor / t_cv:.2f} of the script | no solve {t_none:.2f} s, {t_none / t_cv:.2f} "
              f"| one refinement {t_once:.2f} s, {t_once / t_cv:.2f}", flush=True)
    if args.record:
        cmd = "python benchmarks/speed.py " + " ".join(sys.argv[1:])
        lines = [f"\n## Speed and memory by session size ({commit()})\n", f"    {cmd}\n",
                 "| images | handeye solve | peak MB | OpenCV script | peak MB | ratio | floor | floor / script "
                 "| no solve / script | one refinement | its ratio |",
                 "|---|---|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {n} | {a:.2f} s | {ma:.0f} | {b:.2f} s | {mb:.0f} | {a / b:.2f} | {f:.2f} s | {f / b:.2f} "
                  f"| {z / b:.2f} | {o:.2f} s | {o / b:.2f} |" for n, a, b, ma, mb, f, o, z in rows]
        results = Path(__file__).with_name("RESULTS.md")
        with results.open("a") as fh:
            fh.write("\n".join(lines) + "\n")
        print(f"appended to {results}")
    if args.keep is None:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
