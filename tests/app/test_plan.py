"""``handeye plan`` through CliRunner and the installed entry point: the plan, and one-line errors."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import pose_rotvec_from_transform, transform_from_pose_rotvec
from handeye_cli.io.board_file import write_board
from handeye_cli.io.camera_file import write_camera

from ..conftest import one_line_error
from ..core.test_plan import rig_plan_setup, scara_plan_setup


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def pose_text(a2b) -> str:
    return ",".join(f"{v:.9f}" for v in pose_rotvec_from_transform(a2b))


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """Board and camera files and the pose options of the simulator's eye-in-hand rig."""
    folder = tmp_path_factory.mktemp("plan-cell")
    ps = rig_plan_setup("eye-in-hand")
    write_board(folder / "board.yaml", ps.board)
    write_camera(folder / "camera.yaml", ps.camera)
    args = ["--board", folder / "board.yaml", "--camera", folder / "camera.yaml",
            "--start-pose", pose_text(ps.gripper2base_start), "--cam2gripper", pose_text(ps.cam2hand),
            "--target2base", pose_text(ps.target2world)]
    return folder, args


def test_plan_prints_the_stations_and_the_prediction_and_writes_the_files(cell, tmp_path):
    _, args = cell
    res = run("plan", *args, "--stations", "5", "-o", tmp_path / "plan.yaml", "--urscript", tmp_path / "plan.script",
              "--urscript-move", "movej", "--dwell", "2.5")
    assert res.exit_code == 0, res.stderr
    assert "5 stations (eye-in-hand)" in res.output
    assert "predicted 1-sigma of cam2gripper (corners 0.1 px, robot 0.1 mm / 0.01 deg per axis)" in res.output
    assert "after 3..5 stations" in res.output
    assert f"wrote {tmp_path / 'plan.yaml'}, {tmp_path / 'plan.script'}" in res.output
    data = yaml.safe_load((tmp_path / "plan.yaml").read_text())
    assert len(data["stations"]) == 5
    script = (tmp_path / "plan.script").read_text()
    assert script.count("  movej(p[") == 6 and script.count("  sleep(2.5)") == 5


def test_plan_accepts_urscript_pose_literals_and_the_eye_to_hand_options(tmp_path):
    ps = rig_plan_setup("eye-to-hand")
    write_board(tmp_path / "board.yaml", ps.board)
    write_camera(tmp_path / "camera.yaml", ps.camera)
    literal = "p[" + ", ".join(f"{v:.9f}" for v in pose_rotvec_from_transform(ps.gripper2base_start)) + "]"
    res = run("plan", "--setup", "eye-to-hand", "--board", tmp_path / "board.yaml", "--camera",
              tmp_path / "camera.yaml", "--start-pose", literal, "--cam2base", pose_text(ps.cam2hand),
              "--target2gripper", pose_text(ps.target2world), "--stations", "4", "-o", tmp_path / "p.yaml")
    assert res.exit_code == 0, res.stderr
    data = yaml.safe_load((tmp_path / "p.yaml").read_text())
    assert data["sigma"]["name"] == "cam2base" and "target2gripper_pose" in data["start"]
    np.testing.assert_allclose(data["start"]["tcp_pose"], pose_rotvec_from_transform(ps.gripper2base_start),
                               atol=1e-9)


@pytest.mark.parametrize("change, code, message", [
    ({"--start-pose": "0.1,0.2,0.3"}, 2, "expected 6 numbers x,y,z,rx,ry,rz"),
    ({"--start-pose": "0.1,0.2,0.3,a,b,c"}, 2, "expected 6 numbers"),
    ({"--cam2gripper": "1,2,3,4,5,nan"}, 2, "expected 6 numbers"),
    ({"--target2base": None}, 2, "give two of --cam2gripper"),
    ({"--target2base": None, "--target2gripper": "0,0,0,0,0,0"}, 2, "give --target2base (--target2gripper is for"),
    ({"--stations": "2"}, 2, "--stations must be from 3"),
    ({"--max-travel-mm": "1"}, 2, "relax --max-travel-mm"),
    ({"--max-tilt-deg": "95"}, 2, "--max-tilt-deg"),
    ({"--distance-m": "0.9,0.3"}, 2, "0 < min < max metres, got 0.9, 0.3: check --distance-m"),
    ({"--workspace-m": "1,1,1,0,0,0"}, 2, "each min below its max, got 1, 1, 1, 0, 0, 0: check --workspace-m"),
    ({"--board": "missing.yaml"}, 1, "missing.yaml"),
    ({"--start-pose": None}, 2, "give the TCP's start pose: --start-pose X,Y,Z,RX,RY,RZ or --robot HOST"),
    ({"--robot": "127.0.0.1"}, 2, "(not both)"),
])
def test_bad_input_is_one_line_with_the_right_exit_status(cell, tmp_path, change, code, message):
    folder, args = cell
    opts = dict(zip(args[::2], args[1::2]))
    for key, value in change.items():
        if value is None:
            opts.pop(key)
        else:
            opts[key] = value
    flat = [x for kv in opts.items() for x in kv]
    res = run("plan", *flat, "-o", tmp_path / "plan.yaml")
    assert res.exit_code == code, res.output
    assert message in one_line_error(res)
    assert not (tmp_path / "plan.yaml").exists()


def test_a_camera_file_without_the_image_size_is_a_data_error(cell, tmp_path):
    folder, args = cell
    text = (folder / "camera.yaml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith(("image_width", "image_height"))]
    (tmp_path / "camera.yaml").write_text("\n".join(lines) + "\n")
    opts = dict(zip(args[::2], args[1::2]))
    opts["--camera"] = tmp_path / "camera.yaml"
    res = run("plan", *[x for kv in opts.items() for x in kv], "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 1
    assert "image size" in one_line_error(res)


@pytest.mark.slow
def test_the_installed_command_gives_one_line_and_exit_2_for_a_bad_pose():
    exe = shutil.which("handeye", path=str(__import__("pathlib").Path(sys.executable).parent))
    if exe is None:
        pytest.skip("the handeye entry point is not installed beside this Python")
    res = subprocess.run([exe, "plan", "--start-pose", "1,2", "--board", "b.yaml", "--camera", "c.yaml"],
                         capture_output=True, text=True)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--start-pose" in lines[0], res.stderr


def test_plan_help_loads_no_opencv():
    code = ("from handeye_cli.app.cli import main\ntry:\n    main(['plan', '--help'])\nexcept SystemExit:\n    pass\n"
            "import sys\nprint('cv2' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "False"


@pytest.mark.slow
def test_the_start_pose_is_read_from_the_robot(cell, tmp_path):
    """--robot HOST: the start pose is the TCP pose the controller reports (the RTDE emulator, real ur_rtde)."""
    pytest.importorskip("rtde_receive")
    from tests.support.emulator_process import free_loopback_host, running_emulator

    folder, args = cell
    opts = dict(zip(args[::2], args[1::2]))
    start = [float(v) for v in opts.pop("--start-pose").split(",")]
    flat = [x for kv in opts.items() for x in kv]
    host = free_loopback_host()
    with running_emulator({"stations": [{"pose": start, "dwell_s": 60}]}, host):
        res = run("plan", *flat, "--robot", host, "--stations", "4", "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 0, res.output + res.stderr
    assert f"start pose read from {host}: " in res.output
    data = yaml.safe_load((tmp_path / "plan.yaml").read_text())
    np.testing.assert_allclose(data["start"]["tcp_pose"], start, rtol=0, atol=1e-12)
    with running_emulator({"move_s": 10, "stations": [{"pose": start, "dwell_s": 0.1},
                                                      {"pose": [0.3, 0.1, 0.4, 0, 3.1, 0], "dwell_s": 1}]}, host,
                          clock_origin="launch"):
        time.sleep(3.0)  # in the middle of the 10 s move
        res = run("plan", *flat, "--robot", host, "-o", tmp_path / "moving.yaml")
    assert res.exit_code == 1 and "is moving: plan from a still, enabled arm" in one_line_error(res)
    assert not (tmp_path / "moving.yaml").exists()


@pytest.mark.parametrize("change, message", [
    ({"--max-travel-mm": "7000"}, "the largest travel from the start must be more than 0 and at most 6000 mm, got "
                                  "7000 mm: check --max-travel-mm"),
    ({"--robot-sigma-mm": "0"}, "check --robot-sigma-mm"),
    ({"--robot-sigma-mm": "1e6"}, "is beyond any robot cell's, got robot_sigma_m 1000 (at most 0.1 m): check "
                                  "--robot-sigma-mm"),
    ({"--pixel-sigma": "1e3"}, "(at most 100 px): check --pixel-sigma"),
    ({"--urscript-move": "movej", "--dwell": "-1"}, "--dwell must be a positive number of seconds"),
])
def test_a_limit_is_checked_once_and_named_by_its_flag(cell, tmp_path, change, message):
    """Limits are checked where the request's part is made (in SI units) and the command line names the flag."""
    _, args = cell
    res = run("plan", *args, *[x for kv in change.items() for x in kv], "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 2, res.output
    assert message in one_line_error(res)
    assert not (tmp_path / "plan.yaml").exists()


@pytest.mark.parametrize("setup, fixed", [("eye-in-hand", None), ("eye-to-hand", "z=-50+-0.5")])
def test_a_four_axis_plan_says_its_dof_and_the_z_that_comes_from_the_user(tmp_path, setup, fixed):
    ps = scara_plan_setup(setup)
    write_board(tmp_path / "board.yaml", ps.board)
    write_camera(tmp_path / "camera.yaml", ps.camera)
    x_name, t_name = ("cam2gripper", "target2base") if setup == "eye-in-hand" else ("cam2base", "target2gripper")
    res = run("plan", "--setup", setup, "--board", tmp_path / "board.yaml", "--camera", tmp_path / "camera.yaml",
              "--start-pose", pose_text(ps.gripper2base_start), f"--{x_name}", pose_text(ps.cam2hand),
              f"--{t_name}", pose_text(ps.target2world), "--stations", "5", "--robot-dof", "4",
              *(["--fixed", fixed] if fixed else []), "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 0, res.output
    frame = x_name.split("2")[1]
    sigma_mm = 0.5 if fixed else 1.0
    assert "robot: 4 axes (x, y, z and a yaw about base z; the tool z kept along base z)" in res.output
    row = re.search(r"translation \[mm\]  [0-9.]+ [0-9.]+ ([0-9.]+)", res.output)
    assert row is not None and float(row.group(1)) == sigma_mm
    source = "given with --fixed" if fixed else "assumed (none given with --fixed)"
    assert (f"the z of {x_name}'s translation ({frame} frame): from you, not from the motions: its 1-sigma is the "
            f"{sigma_mm:g} mm {source}") in res.output
    value = "-50" if fixed else "VALUE_MM"
    assert f"solve will need --fixed z={value}+-{sigma_mm:g}" in res.output
    data = yaml.safe_load((tmp_path / "plan.yaml").read_text())
    assert data["robot_dof"] == 4
    assert data["sigma"]["translation_mm"][2] == pytest.approx(sigma_mm)
    assert {k: data["fixed"][k] for k in ("component", "transform", "frame", "value_mm", "sigma_mm", "source")} == {
        "component": "z", "transform": x_name, "frame": frame, "value_mm": -50.0 if fixed else None,
        "sigma_mm": sigma_mm, "source": "given" if fixed else "assumed"}
    for station in data["stations"]:  # every station a yaw of the tool-down start
        tool_z = transform_from_pose_rotvec(station["tcp_pose"])[:3, 2]
        np.testing.assert_allclose(tool_z, [0.0, 0.0, -1.0], atol=1e-9)


@pytest.mark.parametrize("extra, message", [
    (["--robot-dof", "5"], "the robot's axes must be 4 (x, y, z and a yaw about base z: a SCARA) or 6, got 5: "
                           "check --robot-dof"),
    (["--robot-dof", "4"], "a 4-axis arm keeps its tool z along the base z, but the start pose's is"),
    (["--fixed", "q=1"], "fixed component 'q=1' is not AXIS=VALUE_MM"),
])
def test_bad_four_axis_input_is_one_line_and_exit_2(cell, tmp_path, extra, message):
    folder, args = cell  # the 6-axis rig: its start tilts the tool
    res = run("plan", *args, *extra, "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 2, res.output
    assert message in one_line_error(res)
    assert not (tmp_path / "plan.yaml").exists()


def test_a_four_axis_plan_refuses_a_component_its_motions_determine(tmp_path):
    ps = scara_plan_setup("eye-in-hand")
    write_board(tmp_path / "board.yaml", ps.board)
    write_camera(tmp_path / "camera.yaml", ps.camera)
    res = run("plan", "--board", tmp_path / "board.yaml", "--camera", tmp_path / "camera.yaml",
              "--start-pose", pose_text(ps.gripper2base_start), "--cam2gripper", pose_text(ps.cam2hand),
              "--target2base", pose_text(ps.target2world), "--robot-dof", "4", "--fixed", "x=10",
              "-o", tmp_path / "plan.yaml")
    assert res.exit_code == 2, res.output
    assert ("a 4-axis arm's motions leave the z of the translation open, not its x: fix z or board_z "
            "(--fixed z=VALUE_MM+-SIGMA_MM)") in one_line_error(res)
    assert not (tmp_path / "plan.yaml").exists()
