"""``handeye capture --view``: the live view's server, its page in headless Chromium, and its actions.

The emulator tests run the capture as a subprocess against the RTDE controller emulator
with a video file as the camera (the scene of tests/capture/test_loop.py, here the fixture
``video_scene``), read the URL it prints and talk to the page's server as the page does:
``POST /action`` with the JSON the page's buttons send. A "remote" client is a socket
bound to the source address 127.0.0.3 before it connects to a server on 127.0.0.2 (or
127.0.0.1): on Linux the whole of 127.0.0.0/8 is loopback, so no network is needed, yet
the server sees a client address other than 127.0.0.1.
"""

from __future__ import annotations

import http.client
import json
import re
import shutil
import socket
import struct
import subprocess
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.capture import capture
from handeye_cli.capture import view as view_module
from handeye_cli.capture import view_server, view_state
from handeye_cli.capture.view import LiveView
from handeye_cli.capture.view_state import PreviewFrame, ViewState, parse_view_address
from handeye_cli.core.coverage import TARGET_ROTATION_DEG, PoseSpread, board_fill, next_pose_hint, spread_targets
from handeye_cli.core.errors import UsageError
from handeye_cli.io.poses import CAPTURE_CSV_COLUMNS
from tests.capture import test_loop
from tests.capture.session_files import assert_readable_session, csv_rows
from tests.capture.test_loop import (
    N_GOOD,
    SETTLE_S,
    TIME_SCALE,
    Terminal,
    capture_argv,
    needs_ur_rtde,
    one_error_line,
)
from tests.support.emulator_process import free_loopback_host, running_emulator

#: serves the live view and talks to it over HTTP: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow

#: the fixture of test_loop.py (stations, their videos, the board), shared: pytest finds it by this name
video_scene = test_loop.scene

PAGE = Path(view_module.__file__).with_name("view.html")
URL_LINE = re.compile(r"live view: (http://[0-9.]+:\d+/)")


# --------------------------------------------------------------------------------------
# Talking to the server as the page does
# --------------------------------------------------------------------------------------


def request(url: str, path: str, method: str = "GET", body: bytes | None = None, source: str | None = None,
            headers: dict[str, str] | None = None, timeout_s: float = 10.0) -> tuple[int, dict[str, str], bytes]:
    """One HTTP request; ``source`` is the client's own address (a 127.0.0.N to look remote)."""
    parts = urlsplit(url)
    assert parts.hostname is not None and parts.port is not None
    connection = http.client.HTTPConnection(parts.hostname, parts.port, timeout=timeout_s,
                                            source_address=(source, 0) if source else None)
    try:
        connection.request(method, path, body=body, headers=headers or {})
        response = connection.getresponse()
        return response.status, {k.lower(): v for k, v in response.getheaders()}, response.read()
    finally:
        connection.close()


def post_action(url: str, action: str, source: str | None = None) -> tuple[int, dict]:
    """What the page's Take and Undo buttons send (see test_page_posts_what_the_tests_post)."""
    status, _, body = request(url, "/action", "POST", json.dumps({"action": action}).encode(), source,
                              {"Content-Type": "application/json"})
    return status, json.loads(body)


def state_of(url: str, source: str | None = None) -> dict:
    status, _, body = request(url, "/state.json", source=source)
    assert status == 200
    return json.loads(body)


def open_stream(url: str, receive_buffer: int | None = None) -> socket.socket:
    parts = urlsplit(url)
    assert parts.hostname is not None and parts.port is not None
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if receive_buffer is not None:  # before connecting: a small window makes a stalled reader fill up fast
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
    sock.settimeout(10.0)
    sock.connect((parts.hostname, parts.port))
    sock.sendall(f"GET /stream.mjpg HTTP/1.1\r\nHost: {parts.netloc}\r\n\r\n".encode())
    return sock


def read_frames(sock: socket.socket, frames: int, timeout_s: float = 10.0) -> bytes:
    """Read from an MJPEG stream until ``frames`` parts have arrived (bounded in time)."""
    data = b""
    deadline = time.monotonic() + timeout_s
    while data.count(b"--handeyeframe\r\n") < frames and time.monotonic() < deadline:
        chunk = sock.recv(65536)
        if not chunk:
            break
        data += chunk
    return data


def abort(sock: socket.socket) -> None:
    """Close with a reset (SO_LINGER 0), as a browser tab that is killed does."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


def view_url(term: Terminal) -> str:
    """The URL the capture printed (``live view: http://127.0.0.1:PORT/; ...``), once its line is complete."""
    term.expect("\n", start=term.expect("live view: http://"))
    match = URL_LINE.search(term.text)
    assert match, term.text
    return match.group(1)


def held_station(stations) -> dict:
    """The first good station of a scene, held for ten minutes: the arm is still whenever a sample is asked for."""
    return {"move_s": 1.0, "stations": [{"pose": stations.good_poses[0].tolist(), "dwell_s": 600.0}]}


# --------------------------------------------------------------------------------------
# Without the emulator: the option, the pure pieces, the server on its own
# --------------------------------------------------------------------------------------


def test_parse_view_address():
    assert parse_view_address("8080") == ("127.0.0.1", 8080)
    assert parse_view_address("0") == ("127.0.0.1", 0)
    assert parse_view_address("127.0.0.2:0") == ("127.0.0.2", 0)
    assert parse_view_address("0.0.0.0:65535") == ("0.0.0.0", 65535)
    assert parse_view_address("[::1]:8080") == ("::1", 8080)
    assert parse_view_address("localhost:9000") == ("localhost", 9000)
    assert parse_view_address(" cell-pc.lab:80 ") == ("cell-pc.lab", 80)
    for bad, text in [("", "expects [HOST:]PORT"), ("65536", "0-65535"), ("127.0.0.1:99999", "0-65535"),
                      ("host:", "expects [HOST:]PORT"), ("abc", "port number"), ("-1", "port number"),
                      ("300.1.1.1:80", "no IP address or host name"), ("a b:80", "no IP address or host name"),
                      ("[::g]:80", "expects [HOST:]PORT"), ("[1::2::3]:80", "no IPv6 address"),
                      ("1:2:3", "expects [HOST:]PORT")]:
        with pytest.raises(UsageError, match=re.escape(text)):
            parse_view_address(bad)


@needs_ur_rtde
def test_bad_view_option_is_one_line_exit_2(tmp_path, video_scene):
    common = ["--robot", "127.0.0.1", "--camera", str(video_scene.still_video), "--board", str(video_scene.board_file),
              "--auto"]
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    try:
        cases = [
            (["--view", "70000"], "--view port must be 0-65535"),
            (["--view", "127.0.0.1:x"], "--view expects [HOST:]PORT with a port number"),
            (["--view-allow-remote"], "--view-allow-remote needs --view"),
            (["--view", f"127.0.0.1:{taken.getsockname()[1]}"], "cannot serve the live view on 127.0.0.1:"),
            (["--view", "192.0.2.1:0"], "cannot serve the live view on 192.0.2.1:0"),  # not this machine's
        ]
        for k, (extra, text) in enumerate(cases):
            out = tmp_path / f"s{k}"
            result = CliRunner().invoke(capture, [*common, "--out", str(out), *extra])
            assert result.exit_code == 2, (extra, result.output, result.stderr)
            assert text in one_error_line(result.stderr), extra
            assert not out.exists()  # refused before anything is opened or written
    finally:
        taken.close()


def test_board_fill_and_spread_targets():
    square = np.array([[100.0, 100.0], [300.0, 100.0], [300.0, 250.0], [100.0, 250.0], [200.0, 180.0]])
    assert board_fill(square, (400, 300)) == pytest.approx(200 * 150 / (400 * 300), rel=1e-12)
    rng = np.random.default_rng(18)
    cloud = rng.uniform([50, 40], [350, 260], size=(500, 2))
    hull = cv2.convexHull(cloud.astype(np.float32))
    assert board_fill(cloud, (400, 300)) == pytest.approx(cv2.contourArea(hull) / 120000, rel=1e-5)
    assert board_fill(square[:2], (400, 300)) == 0.0
    assert board_fill(np.array([[0, 0], [1, 1], [2, 2]]), (400, 300)) == 0.0  # on one line

    spread = PoseSpread(4, 12.0, 200.0, 1, 25.0, 5.0, 40.0, 0.2)
    targets = {t.name: t for t in spread_targets(spread)}
    assert targets["rotation between poses"].value == 12.0 and not targets["rotation between poses"].met
    assert targets["rotation between poses"].target == TARGET_ROTATION_DEG
    assert targets["board tilt about camera x"].met and not targets["board tilt about camera y"].met
    assert not targets["rotation axes"].met and targets["distance range / mean"].met
    assert "more rotation needed" in next_pose_hint(spread)  # the hint asks for the first unmet target
    assert all(t.value is None for t in spread_targets(PoseSpread(1, 0.0, 0.0, 0)))


def test_page_posts_what_the_tests_post_and_never_writes_html():
    page = PAGE.read_text(encoding="utf-8")
    assert 'fetch("/action", {method: "POST", headers: {"Content-Type": "application/json"}' in page
    assert "JSON.stringify({action: action})" in page and 'act("take")' in page and 'act("undo")' in page
    # everything from the capture (image names, messages) goes in as text, never as HTML
    for sink in ("innerHTML", "outerHTML", "insertAdjacentHTML", "document.write"):
        assert sink not in page
    assert 'encodeURIComponent(sample.image)' in page
    assert not re.search(r"""(src|href)=["']?https?:""", page), "the page loads nothing from elsewhere"


@contextmanager
def served_state(mode: str = "interactive", host: str = "127.0.0.1"):
    """A server (no capture loop) over a ViewState the test fills in."""
    live = LiveView.bind((host, 0), allow_remote=False, interactive=mode == "interactive")
    state = ViewState(mode, 15, 54, "/tmp/<session>")
    live.server.state = live.state = state
    lines: list[str] = []
    live._echo = lines.append
    thread = threading.Thread(target=live.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield live, state, lines
    finally:
        state.close()
        live.server.shutdown()
        live.server.server_close()
        thread.join(timeout=5)


def test_server_routes_actions_and_refusals(monkeypatch):
    monkeypatch.setattr(view_server, "FRAME_WAIT_S", 0.2)
    with served_state() as (live, state, lines):
        url = live.url
        status, headers, body = request(url, "/")
        assert status == 200 and body == PAGE.read_bytes()
        assert "default-src 'self'" in headers["content-security-policy"]
        assert request(url, "/frame.jpg?after=-1")[0] == 204  # no frame yet: the page asks again
        state.put_frame(PreviewFrame(b"\xff\xd8jpeg\xff\xd9", 7, time.time(), 54))
        status, headers, body = request(url, "/frame.jpg?after=-1")
        assert status == 200 and headers["x-frame-number"] == "7" and headers["x-corners"] == "54"
        assert body == b"\xff\xd8jpeg\xff\xd9" and headers["cache-control"] == "no-store"
        assert request(url, "/frame.jpg?after=7")[0] == 204  # nothing newer
        assert request(url, "/frame.jpg?after=x")[0] == 400
        state.put_session({"samples": [], "coverage": None, "spread": None}, {"<b>x</b>.png": b"thumb"})
        assert request(url, "/thumb/%3Cb%3Ex%3C%2Fb%3E.png")[2] == b"thumb"
        assert request(url, "/thumb/../../etc/passwd")[0] == 404  # thumbnails come from memory, by name
        assert request(url, "/nothing")[0] == 404

        json_header = {"Content-Type": "application/json"}
        assert request(url, "/action", "POST", b"action=take", headers={
            "Content-Type": "application/x-www-form-urlencoded"})[0] == 415  # what a cross-site form sends
        assert request(url, "/action", "POST", b'{"action": "take"}', headers={
            **json_header, "Origin": "http://evil.example"})[0] == 403
        netloc = urlsplit(url).netloc  # a page of evil.example, its name re-pointed at 127.0.0.1 (DNS rebinding)
        rebound = {**json_header, "Host": netloc.replace("127.0.0.1", "evil.example")}
        assert request(url, "/action", "POST", b'{"action": "take"}', headers=rebound)[0] == 403
        assert request(url, "/action", "POST", b'{"action": "take"}', headers={
            **rebound, "Origin": "http://" + rebound["Host"]})[0] == 403
        assert request(url, "/action", "POST", b'{"action": "rm -rf"}', headers=json_header)[0] == 400
        assert request(url, "/action", "POST", b"{", headers=json_header)[0] == 400
        assert post_action(url, "take") == (202, {"accepted": "take"})
        assert post_action(url, "undo") == (202, {"accepted": "undo"})
        assert live.keys() == "\nu"  # the keys the terminal gives for Enter and u
        assert lines == ["live view: take a sample", "live view: undo the last sample"]
        assert live.keys() == ""
        for _ in range(view_state.MAX_PENDING_ACTIONS):
            assert post_action(url, "take")[0] == 202
        assert post_action(url, "take")[0] == 429  # the loop is not reading: bounded
        state.take_actions()

        # from another client address (127.0.0.3 is loopback too, but not this machine's 127.0.0.1)
        snapshot = state_of(url, source="127.0.0.3")
        assert snapshot["actions"]["allowed"] is False and "`view_allow_remote`" in snapshot["actions"]["reason"]
        status, answer = post_action(url, "take", source="127.0.0.3")
        assert status == 403 and "from 127.0.0.3" in answer["error"]
        assert state.take_actions() == []
        assert state_of(url)["actions"] == {"allowed": True, "reason": ""}


@pytest.mark.parametrize(
    "body, headers",
    [
        (b'{"action": ["take"]}', {}),  # not a string: was no reply (an unhashable list)
        (b'{"action": {"take": 1}}', {}),
        (b'{"action": ' + b"[" * 2000 + b"]" * 2000 + b"}", {}),  # 2000 deep: RecursionError, was no reply
        (b"[" * 2000 + b"]" * 2000, {}),
        (b'{"action": "take", "then": "undo"}', {}),  # exactly one key
        (b'{"action": "take"}', {"Content-Length": "\u00b2"}),  # "2" superscript: isdigit(), but int() refuses it
        (b'{"action": "take"}', {"Content-Length": "9" * 5000}),  # more digits than int() reads
        (b'{"action": "take"}', {"Origin": "http://["}),  # urlsplit: "Invalid IPv6 URL"
    ],
    ids=["list", "object", "nested_2000", "nested_array", "extra_key", "superscript_length", "huge_length",
         "bad_origin"],
)
def test_malformed_actions_get_a_json_400_and_the_server_serves_on(body, headers):
    with served_state() as (live, state, _):
        status, answer_headers, answer = request(live.url, "/action", "POST", body,
                                                 headers={"Content-Type": "application/json", **headers})
        assert status == (403 if "Origin" in headers else 400), answer
        assert answer_headers["content-type"] == "application/json; charset=utf-8"
        assert set(json.loads(answer)) == {"error"}
        assert state.take_actions() == []  # nothing reached the capture loop
        assert post_action(live.url, "take") == (202, {"accepted": "take"})  # and the server goes on
        assert state.take_actions() == ["take"]
        assert not [line for line in state.log if "failed" in line]  # no handler died on the way


def test_a_request_target_urlsplit_refuses_gets_an_answer():
    # the absolute form of a request target ("GET http://host/path"), with a broken host
    with served_state() as (live, _, _):
        headers = {"Content-Type": "application/json", "Host": urlsplit(live.url).netloc}  # http.client leaves the URL
        for method, status in (("GET", 400), ("POST", 404)):
            got, _, answer = request(live.url, "http://[", method, b"{}", headers=headers)
            assert got == status and set(json.loads(answer)) == {"error"}
        assert state_of(live.url)["actions"]["allowed"] is True


def test_auto_mode_page_watches_only():
    with served_state(mode="auto") as (live, state, _):
        status, answer = post_action(live.url, "take")
        assert status == 409 and "takes its samples itself (automatic)" in answer["error"]
        assert state_of(live.url)["actions"]["allowed"] is False
        assert state.take_actions() == []


def test_stalled_and_vanished_stream_clients_block_nobody(monkeypatch):
    monkeypatch.setattr(view_server.Handler, "timeout", 4.0)  # CLIENT_TIMEOUT_S, shortened
    with served_state() as (live, state, _):
        frame = np.random.default_rng(1).integers(0, 255, 200_000, dtype=np.uint8).tobytes()  # incompressible
        stop = threading.Event()

        def publish() -> None:  # a camera at ~50 fps
            number = 0
            while not stop.is_set():
                state.put_frame(PreviewFrame(frame, number, time.time(), None))
                number += 1
                time.sleep(0.02)

        publisher = threading.Thread(target=publish, daemon=True)
        publisher.start()
        try:
            stalled = open_stream(live.url, receive_buffer=4096)  # connects, then never reads
            vanished = open_stream(live.url)
            assert read_frames(vanished, 2).count(b"Content-Type: image/jpeg") >= 1
            abort(vanished)
            time.sleep(0.5)
            assert state.streams == 1  # the stalled one, stuck writing to a full socket
            # while the stalled client's thread is stuck writing, everybody else is served: the
            # first answers come while the stalled stream is still open (a server waiting for it
            # would answer only once its socket timeout dropped it, with no stream left)
            for k in range(10):
                assert request(live.url, "/state.json", timeout_s=5)[0] == 200
                assert request(live.url, "/frame.jpg?after=-1", timeout_s=5)[0] == 200
                if k == 0:
                    assert state.streams == 1  # not waiting for the stalled client
                time.sleep(0.1)
            # the stalled client is dropped after its socket timeout: no stream stays open
            deadline = time.monotonic() + 10
            while state.streams > 0 and time.monotonic() < deadline:
                time.sleep(0.1)
            assert state.streams == 0
            stalled.close()
        finally:
            stop.set()
            publisher.join(timeout=5)


# --------------------------------------------------------------------------------------
# Against the emulator, with a video file as the camera
# --------------------------------------------------------------------------------------


@pytest.mark.slow
@needs_ur_rtde
def test_page_take_and_undo_land_like_keyboard_samples(tmp_path, video_scene):
    out = tmp_path / "session"
    host = free_loopback_host()
    with running_emulator(held_station(video_scene), host, time_scale=TIME_SCALE):
        term = Terminal(capture_argv("--robot", host, "--camera", video_scene.still_video, "--out", out, "--board",
                                     video_scene.board_file, "--count", 5, "--settle", SETTLE_S,
                                     "--view", "127.0.0.1:0"))
        stalled = None
        try:
            url = view_url(term)
            assert "take/undo from this machine only" in term.text
            at = term.expect("robot: still")
            term.send("\r")  # the keyboard's sample
            at = term.expect("sample 1/5: 000.png, 54 of 54 corners", start=at)
            assert post_action(url, "take") == (202, {"accepted": "take"})  # the page's sample
            at = term.expect("live view: take a sample", start=at)
            at = term.expect("sample 2/5: 001.png, 54 of 54 corners", start=at)

            # the same files, the same columns, the same session.yaml entries
            rows = csv_rows(out)
            assert [r["image"] for r in rows] == ["000.png", "001.png"]
            assert tuple(rows[0]) == tuple(rows[1]) == CAPTURE_CSV_COLUMNS
            assert all(r[c] != "" for r in rows for c in CAPTURE_CSV_COLUMNS)
            keyboard, page = (cv2.imread(str(out / "images" / n), cv2.IMREAD_UNCHANGED) for n in ("000.png", "001.png"))
            assert keyboard.shape == page.shape == (480, 640, 3) and keyboard.dtype == page.dtype == np.uint8
            meta = yaml.safe_load((out / "session.yaml").read_text())
            assert [s["image"] for s in meta["samples"]] == ["000.png", "001.png"]
            assert meta["samples"][0].keys() == meta["samples"][1].keys()
            assert [s["run"] for s in meta["samples"]] == [1, 1] and [s["corners"] for s in meta["samples"]] == [54, 54]
            assert_readable_session(out, 2)

            # what the page shows of them
            deadline = time.monotonic() + 10
            while len(state_of(url)["samples"]) < 2 and time.monotonic() < deadline:
                time.sleep(0.1)
            state = state_of(url)
            assert [s["image"] for s in state["samples"]] == ["000.png", "001.png"]
            assert all(s["corners"] == 54 and 0.05 < s["fill"] < 1 and s["thumb"] for s in state["samples"])
            assert state["coverage"]["corners"] == 108 and 0 < state["coverage"]["fraction"] <= 1
            status, headers, thumb = request(url, "/thumb/000.png")
            assert status == 200 and headers["content-type"] == "image/jpeg" and thumb[:2] == b"\xff\xd8"
            assert state["prediction"]["status"] == "waiting"  # 2 samples: a solve needs 3
            assert state["robot"]["category"] == "ready" and state["mode"] == "interactive"

            # a stalled viewer and one that vanishes mid-stream
            stalled = open_stream(url, receive_buffer=4096)
            vanishing = open_stream(url)
            part = read_frames(vanishing, 3)
            assert part.startswith(b"HTTP/1.0 200") or part.startswith(b"HTTP/1.1 200")
            assert b"multipart/x-mixed-replace; boundary=handeyeframe" in part and b"\xff\xd8" in part
            abort(vanishing)

            # the page's undo goes the keyboard's way; then the next sample still lands
            assert post_action(url, "undo") == (202, {"accepted": "undo"})
            at = term.expect("removed 001.png (1 samples left)", start=at)
            assert [r["image"] for r in csv_rows(out)] == ["000.png"]
            assert not (out / "images" / "001.png").exists()
            term.send("\r")
            at = term.expect("sample 2/5: 001.png, 54 of 54 corners", start=at)

            # the loop kept its pace with viewers connected, one stalled and one gone: an
            # iteration is a robot read and a 10 ms wait for keys. Bounds are 5x and 100x
            # that, far from what a loop blocked by a client would show (the 10 s socket timeout).
            time.sleep(1.2)  # a full timing window without a sample being taken
            loop = state_of(url)["loop"]
            assert loop["iterations"] >= 10 and loop["mean_ms"] < 50 and loop["max_ms"] < 1000, loop
            term.send("q")
            term.expect("stopped: finished; 2 samples", start=at)
            assert term.process.wait(timeout=15) == 0
            assert term.process.stderr is not None
            assert term.process.stderr.read() == b""
        finally:
            if stalled is not None:
                stalled.close()
            term.close()
    assert [r["image"] for r in csv_rows(out)] == ["000.png", "001.png"]
    assert_readable_session(out, 2)


@pytest.mark.slow
@needs_ur_rtde
@pytest.mark.parametrize("allow_remote", [False, True])
def test_post_from_another_host_is_refused_unless_allowed(tmp_path, video_scene, allow_remote):
    out = tmp_path / "session"
    host = free_loopback_host()
    with running_emulator(held_station(video_scene), host, time_scale=TIME_SCALE):
        term = Terminal(capture_argv("--robot", host, "--camera", video_scene.still_video, "--out", out, "--board",
                                     video_scene.board_file, "--count", 3, "--settle", SETTLE_S,
                                     "--view", "127.0.0.2:0", *(["--view-allow-remote"] if allow_remote else [])))
        try:
            url = view_url(term)
            assert urlsplit(url).hostname == "127.0.0.2"
            assert ("take/undo from any host" if allow_remote else "take/undo from this machine only") in term.text
            at = term.expect("robot: still")
            remote = state_of(url, source="127.0.0.3")  # anyone who reaches the socket may watch
            assert remote["actions"]["allowed"] is allow_remote
            status, answer = post_action(url, "take", source="127.0.0.3")
            if allow_remote:
                assert status == 202
                at = term.expect("sample 1/3: 000.png, 54 of 54 corners", start=at)
            else:
                assert status == 403, answer
                assert "from 127.0.0.3" in answer["error"] and "`view_allow_remote`" in answer["error"]
                time.sleep(1.5)  # long enough for a queued action to have been taken
                assert "live view: take" not in term.text and not list((out / "images").iterdir())
                # the same request from 127.0.0.1 (to the same server on 127.0.0.2) is taken
                assert post_action(url, "take", source="127.0.0.1")[0] == 202
                at = term.expect("sample 1/3: 000.png, 54 of 54 corners", start=at)
            term.send("q")
            term.expect("stopped: finished; 1 sample", start=at)
            assert term.process.wait(timeout=15) == 0
        finally:
            term.close()
    assert_readable_session(out, 1)


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium): the live view is not opened in a browser")
    return exe


def dump_dom(exe: str, url: str, profile: Path, budget_ms: int = 300) -> str:
    """The page's DOM after ``budget_ms`` of virtual time in headless Chromium.

    Virtual time stands still while a fetch is pending, and the page always has a frame
    on its way: 300 ms of it were 30-100 frames (3-10 s) here.
    """
    proc = subprocess.run(
        [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-extensions", "--no-first-run", f"--user-data-dir={profile}", "--window-size=1400,1200",
         f"--virtual-time-budget={budget_ms}", "--dump-dom", url],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0 and "</html>" in proc.stdout, proc.stderr[-2000:]
    return proc.stdout


def dom_number(dom: str, element_id: str) -> int:
    match = re.search(rf'id="{element_id}">(\d+)<', dom)
    assert match, f"#{element_id} holds no number"
    return int(match.group(1))


@pytest.mark.slow
@pytest.mark.browser
@needs_ur_rtde
def test_page_in_headless_chromium_updates_and_shows_the_session(tmp_path, video_scene):
    exe = chromium()
    out = tmp_path / "session"
    host = free_loopback_host()
    lines: list[str] = []
    with running_emulator(video_scene.trajectory, host, time_scale=TIME_SCALE):
        process = subprocess.Popen(
            capture_argv("--robot", host, "--camera", video_scene.video, "--out", out, "--board",
                         video_scene.board_file, "--auto", "--count", N_GOOD + 10, "--settle", SETTLE_S,
                         "--view", "127.0.0.1:0"),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        assert process.stdout is not None
        reader = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)  # type: ignore[arg-type]
        reader.start()
        try:
            deadline = time.monotonic() + 60
            while not any(ln.startswith("sample 2/") for ln in lines) and time.monotonic() < deadline:
                assert process.poll() is None, "".join(lines)
                time.sleep(0.1)
            url = next(m.group(1) for ln in lines if (m := URL_LINE.search(ln)))
            first = dump_dom(exe, url, tmp_path / "profile")
            second = dump_dom(exe, url, tmp_path / "profile")
        finally:
            process.terminate()  # SIGTERM finishes like Ctrl-C
            try:
                _, stderr = process.communicate(timeout=30)
            finally:
                if process.poll() is None:
                    process.kill()
                    process.wait()
            reader.join(timeout=5)
    assert process.returncode == 130 and "Traceback" not in stderr, stderr

    for dom in (first, second):
        # the frame is a fresh JPEG from the server, more than once per page load
        assert re.search(r'<img id="frame" alt="newest camera frame" src="blob:http://127\.0\.0\.1:\d+/', dom)
        assert dom_number(dom, "frames-shown") >= 3
        # the coverage map: grid cells, some hit, and the corners as one path
        coverage = re.search(r'<svg [^>]*id="coverage"[^>]*data-corners="(\d+)"', dom)
        assert coverage and int(coverage.group(1)) >= 2 * 54 and int(coverage.group(1)) % 54 == 0
        assert dom.count('class="cell hit"') >= 4 and 'class="corners"' in dom
        # the sample list, in order, with thumbnails, corner counts and fills
        names = re.findall(r'<li data-image="(\d{3}\.png)">', dom)
        assert len(names) >= 2 and names == [f"{k:03d}.png" for k in range(len(names))]
        assert dom.count('<span class="corners">54/54 corners</span>') == len(names)
        assert len(re.findall(r'<span class="fill">board fill \d+%</span>', dom)) == len(names)
        assert '<img src="/thumb/000.png" alt="000.png">' in dom
        assert 'data-status="' in dom and "rotation between poses" in dom
    assert dom_number(second, "frame-number") > dom_number(first, "frame-number")  # the camera moved on
    # every sample the page listed is in the session
    listed = re.findall(r'<li data-image="(\d{3}\.png)">', second)
    assert set(listed) <= {r["image"] for r in csv_rows(out)}
