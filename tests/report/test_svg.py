"""The SVG plots of the HTML report: well-formed, one mark per image, escaped names, round ticks."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace

import pytest

from handeye_cli.report.svg import (
    BAD_CSS,
    GOOD_CSS,
    image_anchor,
    nice_ticks,
    svg_camera_poses,
    svg_error_bars,
    svg_error_histogram,
)

SVG = "{http://www.w3.org/2000/svg}"


def test_nice_ticks_are_round_and_cover_the_top():
    assert nice_ticks(0.83) == [0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert nice_ticks(7.0, 4) == [0, 2, 4, 6, 8]
    assert nice_ticks(float("nan")) == nice_ticks(1.0)  # nothing to scale: 0..1
    assert nice_ticks(0.0) == nice_ticks(1.0)


def test_image_anchor_keeps_only_id_characters():
    assert image_anchor("000.png") == "img-000.png"
    assert image_anchor('a b<"c">/d.png') == "img-a_b__c___d.png"


@pytest.mark.parametrize("plot", ["bars", "histogram", "poses"])
def test_plots_are_well_formed_svg(verified, plot):
    v = verified.verification
    svg = {
        "bars": lambda: svg_error_bars(v),
        "histogram": lambda: svg_error_histogram(v),
        "poses": lambda: svg_camera_poses(v, verified.board),
    }[plot]()
    root = ET.fromstring(svg)
    assert root.tag == f"{SVG}svg" and float(root.get("width")) > 0 and float(root.get("height")) > 0
    if plot == "bars":
        bars = [e for e in root.iter(f"{SVG}rect") if "rms" in e.get("class", "").split()]
        assert len(bars) == len(v.images) and {b.get("fill") for b in bars} == {GOOD_CSS}
    if plot == "poses":
        cams = [e for e in root.iter(f"{SVG}g") if e.get("class") == "camera"]
        assert len(cams) == len(v.images)


def test_image_names_are_escaped_in_the_plots(verified):
    v = verified.verification
    v = replace(v, images=[replace(c, name=f"<x&{k}>.png") for k, c in enumerate(v.images)], max_rms_px=0.01)
    for svg in (svg_error_bars(v), svg_camera_poses(v, verified.board)):
        root = ET.fromstring(svg)  # raw < or & in a name would not parse
        titles = [e.text for e in root.iter(f"{SVG}title")]
        assert any(t.startswith("<x&0>.png") for t in titles)
    bars = [e for e in ET.fromstring(svg_error_bars(v)).iter(f"{SVG}rect") if "rms" in e.get("class", "").split()]
    assert {b.get("fill") for b in bars} == {BAD_CSS}  # every image above a 0.01 px threshold
