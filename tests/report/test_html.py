"""``handeye verify --report``: the HTML page's structure, its escaping, and Chromium's view of it."""

from __future__ import annotations

import base64
import shutil
import subprocess
from dataclasses import replace
from html.parser import HTMLParser

import cv2
import numpy as np
import pytest
import yaml

from handeye_cli.report.html import render_html
from handeye_cli.report.svg import BAD_CSS, CV_CSS, GOOD_CSS

from .conftest import run

#: verifies rendered sessions with every output, and opens the page in Chromium: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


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


def test_html_report_is_self_contained_with_every_plot(report_run):
    out, res = report_run
    assert f"wrote {out / 'report.html'}" in res.output
    text = (out / "report.html").read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>\n") and text.endswith("</body></html>")
    assert "$" not in text  # every placeholder of the template was filled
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
    # Cross-validation adds a column to the per-image table; no skipped images, no skipped list.
    assert "CV RMS px" in text and 'id="skipped"' not in text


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


def test_strings_from_the_user_are_escaped(verified):
    """Image names, skip reasons and the result's method cannot inject markup into the page."""
    evil = '<b id="x">&"'
    v = verified.verification
    images = [replace(c, name=f"{evil}{k}.png") for k, c in enumerate(v.images)]
    res = replace(v.result, method=evil)
    v = replace(v, images=images, result=res, skipped={f"{evil}.png": evil}, cross_validation=None)
    text = render_html(replace(verified, verification=v), overlays={})
    tree = Tree()
    tree.feed(text)
    assert all(a.get("id") != "x" for a in tree.find("b"))  # the summary's own <b> only
    assert "&lt;b id=&quot;x&quot;&gt;&amp;&quot;" in text
    assert len(tree.find("li", inside=None)) == 1 + len(v.notes) and 'id="skipped"' in text
    # Anchors keep only characters safe in an id; each bar still links to its row's image.
    anchors = {a["href"] for a in tree.find("a", inside="plot-per-image")}
    assert len(anchors) == 10 and all(set(h[1:]) <= set("img-_.0123456789abcdefghijklmnopqrstuvwxyz") for h in anchors)
    assert not tree.find("figure")  # no overlays given: none embedded


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium): the report is not opened in a browser")
    return exe


@pytest.mark.browser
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


def test_the_report_shows_the_results_error_budget(report_run, solved, tmp_path, eye_in_hand_session):
    out, _ = report_run
    text = (out / "report.html").read_text(encoding="utf-8")
    block = yaml.safe_load(solved.read_text())["error_budget"]
    tree = Tree()
    tree.feed(text)
    assert {"budget", "budget-advice"} <= {a.get("id") for _, a, _ in tree.tags} and "<h2>Error budget</h2>" in text
    budget_table = text.split('<table class="summary" id="budget">', 1)[1].split("</table>", 1)[0]
    p = block["point_cam_mm"]
    assert f"{p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f} mm in the camera frame" in budget_table
    assert f"<b>{block['point_total_mm']:.3f} mm</b> (x, y, z of gripper:" in budget_table
    assert f"{block['point_total_robot_mm']:.3f} mm; cam2gripper translation" in budget_table
    assert f"{block['point_total_corners_mm']:.3f} mm; cam2gripper translation" in budget_table
    advice = text.split('<p id="budget-advice">', 1)[1].split("</p>", 1)[0]
    assert advice == block["advice"].replace("'", "&#x27;")
    # a result without a budget (an older file): no section
    data = yaml.safe_load(solved.read_text())
    del data["error_budget"]
    older = tmp_path / "older.yaml"
    older.write_text(yaml.safe_dump(data, sort_keys=False))
    res = run(older, eye_in_hand_session, "--report", tmp_path / "r.html")
    assert res.exit_code == 0, res.output + res.stderr
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert "Error budget" not in page and 'id="budget' not in page and "$" not in page
