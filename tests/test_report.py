"""``handeye verify --report/--overlays``: the HTML report's structure, the overlays, and Chromium's view of it."""

from __future__ import annotations

import base64
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.verify import verify
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.io.result_file import write_result
from handeye_cli.pipeline.solve import solve_session
from handeye_cli.report.html import BAD_CSS, CV_CSS, DETECTED_BGR, GOOD_CSS, error_magnification, nice_ticks


def run(*args: object):
    return CliRunner().invoke(verify, [str(a) for a in args])


class Tree(HTMLParser):
    """Every start tag with its attributes, and the text inside <svg> elements by id."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str], list[str]]] = []  # (tag, attrs, enclosing svg ids)
        self.stack: list[str] = []
        self.svg_ids: list[str] = []
        self.text: dict[str, str] = {}

    def handle_starttag(self, tag, attrs):
        a = {k: v or "" for k, v in attrs}
        if tag == "svg":
            self.svg_ids.append(a.get("id", ""))
        self.tags.append((tag, a, list(self.svg_ids)))
        if tag not in ("img", "meta", "br", "circle", "line", "rect", "polygon", "polyline", "path"):
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag == "svg" and self.svg_ids:
            self.svg_ids.pop()
        if self.stack and self.stack[-1] == tag:
            self.stack.pop()

    def handle_data(self, data):
        if self.svg_ids:
            self.text[self.svg_ids[-1]] = self.text.get(self.svg_ids[-1], "") + data

    def find(self, tag: str, cls: str | None = None, inside: str | None = None) -> list[dict[str, str]]:
        return [
            a
            for t, a, svgs in self.tags
            if t == tag and (cls is None or cls in a.get("class", "").split()) and (inside is None or inside in svgs)
        ]


@pytest.fixture(scope="module")
def solved(tmp_path_factory, eye_in_hand_session) -> Path:
    s = eye_in_hand_session
    result = solve_session(
        s / "images",
        read_robot_csv(s / "robot.csv"),
        load_board(s / "board.yaml"),
        load_camera(s / "camera.yaml"),
        "eye-in-hand",
        jobs=2,
    )
    out = tmp_path_factory.mktemp("solved") / "handeye.yaml"
    write_result(out, result)
    return out


@pytest.fixture(scope="module")
def bad_result(tmp_path_factory, solved) -> Path:
    """The solved result with its translation moved by 5 mm: every image fails."""
    data = yaml.safe_load(solved.read_text())
    m = np.array(data["transform"]["matrix"])
    m[:3, 3] += [0.0, 0.005, 0.0]
    data["transform"]["matrix"] = m.tolist()
    out = tmp_path_factory.mktemp("bad") / "bad.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


@pytest.fixture(scope="module")
def report_run(tmp_path_factory, solved, eye_in_hand_session):
    out = tmp_path_factory.mktemp("report")
    res = run(
        solved,
        eye_in_hand_session,
        "--cv",
        "5",
        "--report",
        out / "report.html",
        "--overlays",
        out / "overlays",
        "-o",
        out / "report.yaml",
    )
    assert res.exit_code == 0, res.output + res.stderr
    return out, res


def test_html_report_is_self_contained_with_every_plot(report_run):
    out, res = report_run
    assert f"wrote {out / 'report.html'}" in res.output
    text = (out / "report.html").read_text(encoding="utf-8")
    tree = Tree()
    tree.feed(text)
    ids = {a.get("id") for _, a, _ in tree.tags}
    assert {
        "plot-per-image",
        "plot-histogram",
        "plot-poses",
        "plot-poses-top",
        "verdict",
        "per-image",
        "overlays",
    } <= ids
    # Per-image bars: one RMS bar and one cross-validation bar per image, each linked to its overlay.
    assert len(tree.find("rect", "rms", inside="plot-per-image")) == 10
    assert len(tree.find("rect", "cv", inside="plot-per-image")) == 10
    links = {a["href"] for a in tree.find("a", inside="plot-per-image")}
    figures = {f"#{a['id']}" for a in tree.find("figure")}
    assert len(links) == 10 and links == figures
    # Histogram: bins whose counts add up to the corners of all images.
    rep = yaml.safe_load((out / "report.yaml").read_text())
    corners = sum(b["corners"] for b in rep["reprojection"]["per_image"].values())
    assert f"{corners} corners" in tree.text["plot-histogram"]
    assert tree.find("rect", "bin", inside="plot-histogram")
    assert tree.find("polyline", "cv", inside="plot-histogram")
    # Camera poses: one camera per image in each view, and the board.
    for view in ("plot-poses", "plot-poses-top"):
        assert len(tree.find("g", "camera", inside=view)) == 10
        assert len(tree.find("polygon", "board", inside=view)) == 1
    # Overlays embedded as JPEG that decode to the images' size; nothing fetched from elsewhere.
    imgs = tree.find("img")
    assert len(imgs) == 10
    for a in imgs:
        assert a["src"].startswith("data:image/jpeg;base64,")
        img = cv2.imdecode(np.frombuffer(base64.b64decode(a["src"].split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape == (720, 960, 3)
    for _, a, _ in tree.tags:
        for key in ("src", "href"):
            assert not a.get(key, "").startswith(("http:", "https:", "//")), a
    assert not tree.find("script") and not tree.find("link")
    verdict = tree.find("div", "verdict")[0]
    assert "pass" in verdict["class"].split()


def test_failing_images_are_red_in_every_view(tmp_path, bad_result, eye_in_hand_session):
    res = run(bad_result, eye_in_hand_session, "--report", tmp_path / "r.html", "--max-rms-px", "1")
    assert res.exit_code == 1
    tree = Tree()
    tree.feed((tmp_path / "r.html").read_text(encoding="utf-8"))
    assert "fail" in tree.find("div", "verdict")[0]["class"].split()
    bars = tree.find("rect", "rms", inside="plot-per-image")
    assert len(bars) == 10 and all(a["fill"] == BAD_CSS for a in bars)
    assert all(a["stroke"] == BAD_CSS for a in tree.find("g", "camera", inside="plot-poses"))
    assert len(tree.find("tr", "bad")) == 10 and len(tree.find("figure", "bad")) == 10


def test_overlays_show_detected_corners_and_vectors(report_run, eye_in_hand_session):
    out, res = report_run
    files = sorted((out / "overlays").glob("*_overlay.png"))
    assert [f.name for f in files] == [f"{k:03d}_overlay.png" for k in range(10)]
    assert "wrote 10 overlays" in res.output
    src = cv2.imread(str(eye_in_hand_session / "images" / "000.png"), cv2.IMREAD_COLOR)
    ov = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
    assert ov.shape == src.shape
    # The source is grey; the overlay has the detected-corner green on it.
    green = np.all(np.abs(ov.astype(int) - np.array(DETECTED_BGR)) < 40, axis=2)
    assert green.sum() > 200
    assert np.mean(np.any(ov != src, axis=2)) > 0.02


def test_magnification_is_a_round_number_that_makes_errors_visible():
    class C:  # stand-in with errors_px only: error_magnification reads nothing else
        def __init__(self, e):
            self.errors_px = np.asarray(e)

    m = error_magnification([C([0.2, 0.3, 0.4]), C([0.25])], 960)
    assert m in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
    assert 10 <= m * 0.4 <= 60  # the 90th-percentile error drawn at ~24 px (2.5% of 960)
    assert error_magnification([C([30.0])], 960) == 1.0
    assert nice_ticks(0.83) == [0, 0.2, 0.4, 0.6, 0.8, 1.0]


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium): the report is not opened in a browser")
    return exe


def test_report_renders_in_headless_chromium(tmp_path, report_run):
    exe = chromium()
    out, _ = report_run
    shot = tmp_path / "shot.png"
    proc = subprocess.run(
        [
            exe,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--window-size=1400,1400",
            f"--screenshot={shot}",
            (out / "report.html").as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img.shape == (1400, 1400, 3)

    def pixels(css: str) -> int:
        rgb = [int(css[i : i + 2], 16) for i in (1, 3, 5)]
        return int(np.all(np.abs(img.astype(int) - np.array(rgb[::-1])) < 12, axis=2).sum())

    # The green verdict banner and the green bars are drawn; the orange cross-validation bars and
    # histogram outline only exist in the SVG plots, so the plots were rendered.
    assert pixels(GOOD_CSS) > 5000
    assert pixels(CV_CSS) > 500
