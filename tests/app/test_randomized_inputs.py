"""Seeded random mutations of plan.yaml, session.yaml, robot.csv and result files (issue 24).

Each seed mutates one file the way a hand edit, a unit mistake, a cut-short copy or a
hostile file would (tests/support/mutate.py) and runs the command that reads it. Across
every run:

- no internal error: the command ends with exit status 0, or with one line and exit
  status 1 (bad data) or 2 (bad usage), never a traceback;
- nothing the controller (the RTDE emulator, driven by the real ur_rtde client) received
  lies beyond physical bounds or the plan's own limits, and a dry run moves nothing;
- no file is lost: the inputs of solve, verify and export are byte-identical afterwards,
  a refused resume leaves the session byte-identical, and a resumed run (opened, a sample
  added and undone, closed) keeps every earlier image, row and key;
- a refused export writes no file.

The seeds are fixed, so a failure names its seed and the edits that made it.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import random
import re
import shutil
import traceback
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.errors import DataError
from handeye_cli.io.board_file import load_board
from handeye_cli.io.plan_file import load_plan
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.io.session_writer import WRITER_KEYS, RobotReading, SessionWriter
from tests.support.mutate import mutate_csv, mutate_tree

pytestmark = pytest.mark.slow

CALIB_DATA = Path(__file__).resolve().parents[2] / "calib_data"
#: Seeds per file kind; together the runs take under a minute on a 2-core machine. A longer
#: campaign: HANDEYE_FUZZ_SCALE=10 multiplies every count (the first seeds stay the same).
_SCALE = max(1, int(os.environ.get("HANDEYE_FUZZ_SCALE", "1")))
SESSION_SEEDS = range(40 * _SCALE)
RESULT_SEEDS = range(80 * _SCALE)
PLAN_SEEDS = range(12 * _SCALE)
#: A non-finite number as Python, YAML, URScript or JSON would print it.
NON_FINITE = re.compile(r"(?<![A-Za-z])[-+]?\.?(nan|inf|infinity)(?![A-Za-z])", re.IGNORECASE)
#: A decimal number in an exported file (URDF attributes, URScript, YAML, JSON, launch files).
NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
#: No number of an export of a real cell reaches this: translations within tens of metres
#: (millimetres on the pendant: tens of thousands), quaternions and angles within a turn.
EXPORT_LARGEST = 1e5
EXPORT_FORMATS = ("ros2-static-tf", "ros2-launch", "urdf", "ur-pendant", "json", "yaml", "opencv")
#: What any command sent to a UR arm must lie within: the reach of an arm, one turn of a
#: rotation vector, one turn of a joint beyond its +-360 deg (independent of the code's own limits).
REACH_M, ROTATION_VECTOR_RAD, JOINT_RAD = 3.0, 2 * math.pi, 4 * math.pi


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def assert_no_internal_error(res, what: str) -> None:
    """Exit status 0, or one ``error:`` line and exit status 1 or 2; never a traceback."""
    text = res.output + res.stderr
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        trace = "".join(traceback.format_exception(*res.exc_info))
        raise AssertionError(f"{what}: internal error {res.exception!r}\n{text}\n{trace}")
    assert res.exit_code in (0, 1, 2), f"{what}: exit {res.exit_code}\n{text}"
    assert "Traceback" not in text and "internal error" not in text, f"{what}\n{text}"
    if res.exit_code != 0:
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), f"{what}\n{res.stderr}"


def digests(folder: Path) -> dict[str, str]:
    """Every file below ``folder``: its path inside the folder -> SHA-256 of its bytes."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def write_mutated(path: Path, content: str | bytes) -> None:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")


# ------------------------------------------------------------------ capture sessions


@pytest.fixture(scope="module")
def capture_session(tmp_path_factory) -> Path:
    """A capture session written by the capture's own writer from calib_data's images and poses,
    with keys of the user's own (``clock_offset_s``, ``notes``, a sample's ``note``) and a camera file."""
    root = tmp_path_factory.mktemp("fuzz") / "session"
    board_file = CALIB_DATA / "board.yaml"
    poses = read_robot_csv(CALIB_DATA / "robot.csv")
    assert poses.image_names is not None
    writer = SessionWriter.create(root, "eye-in-hand", load_board(board_file), board_file)
    try:
        writer.begin_run({"mode": "auto", "robot_host": "127.0.0.1"})
        for k, name in enumerate(poses.image_names[:12]):
            from handeye_cli.core.geometry import pose_rotvec_from_transform

            reading = RobotReading(pose_rotvec_from_transform(poses.gripper2base[k]), 1000.0 + k,
                                   np.linspace(-1.0, 1.0, 6) + 0.01 * k)
            writer.add((CALIB_DATA / "images" / name).read_bytes(), reading, 1.7e9 + k, 40, None)
        writer.end_run("count reached")
    finally:
        writer.close()
    meta = yaml.safe_load((root / "session.yaml").read_text())
    meta["clock_offset_s"] = -1.7e9 + 1000.0
    meta["notes"] = "lens cleaned before run 1"
    meta["samples"][2]["note"] = "cable in view"
    (root / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    shutil.copy(CALIB_DATA / "camera.yaml", root / "camera.yaml")
    return root


def _kept_keys(meta: object) -> tuple[dict, dict]:
    """The keys of a decoded session.yaml that a rewrite must keep: top-level ones the writer
    does not write, and each sample's keys beyond the writer's own (by image name)."""
    if not isinstance(meta, dict):
        return {}, {}
    top = {k: v for k, v in meta.items() if k not in WRITER_KEYS}
    samples = meta.get("samples") if isinstance(meta.get("samples"), list) else []
    from handeye_cli.io.session_writer import SAMPLE_KEYS

    per_image = {s["image"]: {k: v for k, v in s.items() if k not in SAMPLE_KEYS}
                 for s in samples if isinstance(s, dict) and isinstance(s.get("image"), str)}
    return top, per_image


#: Edits a user makes on purpose, which resume must accept and keep: (what, edit of the decoded session.yaml).
USER_EDITS = (
    ("runs deleted", lambda meta, rng: meta.pop("runs")),
    ("runs emptied", lambda meta, rng: meta.__setitem__("runs", [])),
    ("a key of the user's", lambda meta, rng: meta.__setitem__(f"operator_{rng.randrange(99)}", rng.random())),
    ("a sample's entry deleted", lambda meta, rng: meta["samples"].pop(rng.randrange(len(meta["samples"])))),
    ("a sample's note", lambda meta, rng: rng.choice(meta["samples"]).__setitem__("note", "blurred? check")),
    ("a sample's run forgotten", lambda meta, rng: rng.choice(meta["samples"]).pop("run")),
)


def test_mutated_capture_sessions_are_refused_in_one_line_or_resumed_without_loss(capture_session, tmp_path):
    resumed = solved = 0
    for seed in SESSION_SEEDS:
        rng = random.Random(seed)
        session = tmp_path / f"s{seed}"
        shutil.copytree(capture_session, session)
        if rng.random() < 0.3:
            meta = yaml.safe_load((session / "session.yaml").read_text())
            edits = []
            for name, edit in rng.sample(USER_EDITS, 2):
                edit(meta, rng)
                edits.append(f"session.yaml: {name}")
            (session / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
        elif rng.random() < 0.5:
            data, edits = mutate_tree(yaml.safe_load((session / "session.yaml").read_text()), rng)
            (session / "session.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
            edits = ["session.yaml: " + e for e in edits]
        else:
            text, edits = mutate_csv((session / "robot.csv").read_text(), rng)
            write_mutated(session / "robot.csv", text)
            edits = ["robot.csv: " + e for e in edits]
        what = f"seed {seed}: {'; '.join(edits)}"
        before = digests(session)
        # --count 1: a session that resume accepts is "already holding" a sample, so nothing is opened
        res = invoke("capture", "--resume", "--auto", "--count", 1, "--robot", "127.0.0.1", "--camera", 0,
                     "--out", session)
        assert_no_internal_error(res, what)
        assert res.exit_code != 0, what
        assert digests(session) == before, f"{what}: a refused resume changed the session"
        if "already holds" not in res.stderr:
            continue
        # accepted: a run opened, a sample added and undone, closed, as capture does it
        resumed += 1
        meta_before = yaml.safe_load((session / "session.yaml").read_text())
        rows_before = read_robot_csv(session / "robot.csv")
        writer = SessionWriter.resume(session, None, None)
        try:
            writer.begin_run({"mode": "auto"})
            added = writer.add((CALIB_DATA / "images" / "000.png").read_bytes(),
                               RobotReading(np.array([0.4, 0, 0.3, 0, 3.1, 0]), 2000.0), 1.8e9, 40, None)
            assert writer.undo() is added, what
            assert writer.undo() is None, f"{what}: undo reached a sample of an earlier run"
            writer.end_run("finished")
        finally:
            writer.close()
        after = digests(session)
        for name, digest in before.items():
            if name.startswith("images/"):
                assert after.get(name) == digest, f"{what}: {name} lost or changed"
        rows_after = read_robot_csv(session / "robot.csv")
        assert rows_after.image_names == rows_before.image_names, what
        np.testing.assert_array_equal(rows_after.gripper2base, rows_before.gripper2base, err_msg=what)
        meta_after = yaml.safe_load((session / "session.yaml").read_text())
        top_after, samples_after = _kept_keys(meta_after)
        top_before, samples_before = _kept_keys(meta_before)
        assert top_after == top_before, f"{what}: top-level keys of the user's lost or changed"
        for image, kept in samples_before.items():  # an entry the writer adds for a row may be new
            assert samples_after.get(image) == kept, f"{what}: the keys of {image}'s entry lost or changed"
        if resumed % 4 == 1:  # solve reads what resume accepted, and changes none of it
            solved += 1
            inputs = digests(session)
            res = invoke("solve", session, "-o", tmp_path / f"r{seed}.yaml", "--jobs", 1)
            assert_no_internal_error(res, f"{what}: solve")
            assert digests(session) == inputs, f"{what}: solve changed its inputs"
    assert resumed >= 8 and solved >= 2, (resumed, solved)  # the seeds reach the accepting path too


def test_mutated_robot_csv_of_a_plain_session_never_makes_solve_fail_internally(tmp_path):
    for seed in range(8):
        rng = random.Random(1000 + seed)
        session = tmp_path / f"s{seed}"
        shutil.copytree(CALIB_DATA, session, ignore=shutil.ignore_patterns("handeye.yaml"))
        text, edits = mutate_csv((session / "robot.csv").read_text(), rng)
        write_mutated(session / "robot.csv", text)
        before = digests(session)
        res = invoke("solve", session, "-o", tmp_path / f"r{seed}.yaml", "--jobs", 1)
        assert_no_internal_error(res, f"seed {1000 + seed}: {edits}")
        assert digests(session) == before
        assert (tmp_path / f"r{seed}.yaml").exists() == (res.exit_code == 0)


# ------------------------------------------------------------------ result files


def _translation_scaled(result: dict, rng: random.Random) -> None:
    """The hand-eye translation scaled as a unit mistake or an overflow would (matrix and translation alike)."""
    factor = rng.choice((1000.0, 1e6, 1e300))
    block = result["transform"]
    for row in block["matrix"][:3]:
        row[3] *= factor
    block["translation"] = [v * factor for v in block["translation"]]


def _focal_absurd(result: dict, rng: random.Random) -> None:
    """The camera's focal length or distortion made absurd."""
    camera = result["camera"]
    if rng.random() < 0.5:
        camera["camera_matrix"][0][0] = rng.choice((1e308, 1e-300, -1400.0, 0.0))
    else:
        camera["distortion_coefficients"] = [rng.choice((1e308, 1e7, -1e7))] * len(camera["distortion_coefficients"])


#: Plausible damage of a result file (units, copied numbers) beside the random mutations.
RESULT_EDITS = (_translation_scaled, _focal_absurd)


def test_mutated_result_files_are_exported_and_verified_or_refused_in_one_line(
        solved_eye_in_hand, eye_in_hand_session, tmp_path):
    original = yaml.safe_load(solved_eye_in_hand.read_text())
    session_before = digests(eye_in_hand_session)
    refused = 0
    for seed in RESULT_SEEDS:
        rng = random.Random(2000 + seed)
        if rng.random() < 0.4:
            data = copy.deepcopy(original)
            edit = rng.choice(RESULT_EDITS)
            edit(data, rng)
            edits = [edit.__doc__.split(" (")[0]]
        else:
            data, edits = mutate_tree(original, rng)
        what = f"seed {2000 + seed}: {'; '.join(edits)}"
        result = tmp_path / f"result{seed}.yaml"
        result.write_text(yaml.safe_dump(data, sort_keys=False))
        result_bytes = result.read_bytes()
        for fmt in rng.sample(EXPORT_FORMATS, 2):
            out = tmp_path / f"export{seed}-{fmt}.out"
            res = invoke("export", result, "--format", fmt, "-o", out)
            assert_no_internal_error(res, f"{what}: export {fmt}")
            assert out.exists() == (res.exit_code == 0), f"{what}: export {fmt}"
            assert not list(tmp_path.glob("*.tmp")), what
            refused += res.exit_code != 0
            if res.exit_code == 0:
                text = out.read_text()
                assert not NON_FINITE.search(text), f"{what}: {fmt} wrote a non-finite number"
                largest = max((abs(float(v)) for v in NUMBER.findall(text)), default=0.0)
                assert largest <= EXPORT_LARGEST, f"{what}: {fmt} wrote {largest:g}, beyond any cell"
        if seed % 4 == 0:
            report = tmp_path / f"report{seed}.yaml"
            res = invoke("verify", result, eye_in_hand_session, "-o", report)
            assert_no_internal_error(res, f"{what}: verify")
            assert report.exists() == (res.exit_code in (0, 1) and "error:" not in res.stderr), what
            assert not NON_FINITE.search(res.stdout), f"{what}: verify printed a non-finite figure\n{res.stdout}"
        assert result.read_bytes() == result_bytes, f"{what}: the result file changed"
    assert digests(eye_in_hand_session) == session_before
    assert refused >= 10  # the mutations reach the refusals


# ------------------------------------------------------------------ plans and the controller


def _within_physical_bounds(entry: dict) -> list[str]:
    out = []
    for key in ("pose", "q", "qnear"):
        if key not in entry:
            continue
        values = np.asarray(entry[key], dtype=float)
        if not np.all(np.isfinite(values)):
            out.append(f"{entry['command']}: {key} not finite")
        elif key == "pose" and (np.linalg.norm(values[:3]) > REACH_M
                                or np.linalg.norm(values[3:]) > ROTATION_VECTOR_RAD):
            out.append(f"{entry['command']}: pose {values.tolist()} beyond an arm's reach")
        elif key != "pose" and np.max(np.abs(values)) > JOINT_RAD:
            out.append(f"{entry['command']}: {key} {values.tolist()} beyond a joint's turn")
    for key in ("speed", "acceleration", "deceleration"):
        if key in entry and not (math.isfinite(entry[key]) and entry[key] >= 0):
            out.append(f"{entry['command']}: {key} {entry[key]}")
    return out


def _station_moved(plan: dict, rng: random.Random) -> None:
    """A station hand-edited by 5 to 400 mm along one axis (often beyond the plan's max_travel_mm)."""
    rng.choice(plan["stations"])["tcp_pose"][rng.randrange(3)] += rng.choice((1, -1)) * rng.uniform(0.005, 0.4)


def _station_turned(plan: dict, rng: random.Random) -> None:
    """A station's rotation vector hand-edited by up to 1 rad in one component."""
    rng.choice(plan["stations"])["tcp_pose"][3 + rng.randrange(3)] += rng.uniform(-1.0, 1.0)


def _limits_tightened(plan: dict, rng: random.Random) -> None:
    """The plan's own limits tightened below its stations."""
    plan["constraints"]["max_travel_mm"] = rng.uniform(1.0, 60.0)
    plan["constraints"]["max_rotation_deg"] = rng.uniform(0.5, 10.0)


#: Plausible edits of a plan (the station poses and limits a user may change by hand).
PLAN_EDITS = (_station_moved, _station_turned, _limits_tightened)


def test_mutated_plans_send_nothing_beyond_bounds_or_the_plans_limits(tmp_path):
    pytest.importorskip("rtde_control")
    from tests.capture.test_planned import TIME_SCALE, Twin, beyond_the_plans_limits, make_plan
    from tests.support.emulator_process import free_loopback_host, running_emulator

    (tmp_path / "twin").mkdir()
    twin = Twin(tmp_path / "twin")
    host = free_loopback_host()
    accepted = checked = executed = 0
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        plan = make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        for seed in PLAN_SEEDS:
            rng = random.Random(3000 + seed)
            if rng.random() < 0.5:
                data = copy.deepcopy(plan)
                edit = rng.choice(PLAN_EDITS)
                edit(data, rng)
                edits = [edit.__doc__.split(" (")[0]]
            else:
                data, edits = mutate_tree(plan, rng)
            what = f"seed {3000 + seed}: {'; '.join(edits)}"
            bad = tmp_path / f"plan{seed}.yaml"
            bad.write_text(yaml.safe_dump(data, sort_keys=False))
            try:
                loaded = load_plan(bad)
            except DataError:
                loaded = None
            first = len(emulator.commands())
            res = invoke("capture-plan", bad, "--robot", host)
            assert_no_internal_error(res, f"{what}: dry run")
            assert (res.exit_code == 0) == (loaded is not None), what
            if loaded is not None and res.exit_code == 0 and re.search(r"station +\d+: refused", res.output):
                session = tmp_path / f"session{seed}"  # refused stations: --execute moves nothing
                res = invoke("capture-plan", bad, "--robot", host, "--camera", twin.camera, "--out", session,
                             "--execute", "--yes")
                assert_no_internal_error(res, f"{what}: execute")
                assert res.exit_code == 1 and not session.exists(), what
                executed += 1
            journal = emulator.commands()[first:]
            assert [e for e in journal if e["command"].startswith("move")] == [], f"{what}: the arm was moved"
            assert [p for e in journal for p in _within_physical_bounds(e)] == [], what
            if loaded is not None:
                accepted += 1
                checked += sum(1 for e in journal if "pose" in e)
                assert beyond_the_plans_limits(journal, loaded.data) == [], what
                sent = {tuple(e["pose"]) for e in journal if "pose" in e}
                assert sent <= {tuple(p) for p in loaded.tcp_poses.tolist()}, f"{what}: a pose not of the plan was sent"
    # the seeds reach the controller's checks and the refusal of an execute too
    assert accepted >= 4 and checked >= 6 and executed >= 2, (accepted, checked, executed)
