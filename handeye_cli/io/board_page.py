"""Printable calibration boards at exact physical scale: PNG, SVG and PDF pages.

A page holds the board, a scale bar of a stated nominal length (measure it with a
ruler after printing: a printer or a viewer that scales the page shows up there) and
two lines of text that describe the board. Everything on the page is black
rectangles in millimetres (:class:`PageLayout`), written three ways:

* **PNG**: rasterised with the exact area coverage of every rectangle at the chosen
  DPI (a square edge that falls inside a pixel gives that pixel the grey of the part
  it covers, so the board is at scale to a small fraction of a pixel, not rounded to
  whole pixels), grey 8-bit, with the DPI in the ``pHYs`` chunk;
* **SVG**: width and height in ``mm``, one user unit = 1 mm;
* **PDF**: one page of the paper's size, written here (no dependency), 1 unit =
  1/72 inch, with ``/PrintScaling /None`` so that viewers print it at actual size.

Page coordinates are millimetres from the page's top-left corner, x to the right,
y down; the board's target frame (:mod:`handeye_cli.core.board`) sits at
``PageLayout.board_origin_mm`` with the same axis directions. What the board itself
looks like is the target's (:meth:`handeye_cli.vision.targets.base.Target.black_rects_m`).
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.records import record
from handeye_cli.io.atomic import atomic_write_bytes, atomic_write_text
from handeye_cli.vision.targets.base import MM_PER_INCH, Target, fmt_mm, pixel_coverage, rasterise_spans

#: Paper sizes (width, height) in millimetres, portrait.
PAPER_SIZES_MM: dict[str, tuple[float, float]] = {"A4": (210.0, 297.0), "A3": (297.0, 420.0), "letter": (215.9, 279.4)}
#: White margin kept free on every side of the page (printers cannot print to the edge).
PAGE_MARGIN_MM = 6.0
#: Height below the board for the scale bar and the two text lines.
FOOTER_MM = 16.5
DPI_RANGE = (72, 600)
IMAGE_SUFFIXES = (".png", ".svg", ".pdf")


@record
class Rect:
    """A black rectangle on the page, millimetres from the top-left page corner (y down)."""

    x_mm: float
    y_mm: float
    w_mm: float
    h_mm: float


@record
class TextLine:
    """A line of text: left end of its baseline at (x_mm, y_mm), cap height about ``size_mm``."""

    x_mm: float
    y_mm: float
    size_mm: float
    text: str


@record
class PageLayout:
    """What is printed on one page.

    Attributes
    ----------
    paper : paper name (``A4``, ``A3``, ``letter``).
    page_mm : (width, height) of the page as laid out (landscape when wider than high).
    board : the board printed.
    board_origin_mm : (x, y) page position of the board's target-frame origin (its
        outer top-left corner).
    rects : every black rectangle of the page (board, scale bar); none overlap.
    texts : the text lines.
    scale_bar_mm : nominal length of the scale bar (outer edge to outer edge of its end ticks).
    scale_bar_origin_mm : (x, y) page position of the bar's left end (top of the bar).
    """

    paper: str
    page_mm: tuple[float, float]
    board: Target
    board_origin_mm: tuple[float, float]
    rects: list[Rect]
    texts: list[TextLine]
    scale_bar_mm: float
    scale_bar_origin_mm: tuple[float, float]

    @property
    def landscape(self) -> bool:
        return self.page_mm[0] > self.page_mm[1]


def _page_for(board: Target, paper: str) -> tuple[float, float] | None:
    """The page (width, height) mm, portrait or landscape, that the board fits; None if neither."""
    w_m, h_m = board.size_m
    board_mm = (w_m * 1000.0, h_m * 1000.0)
    w, h = PAPER_SIZES_MM[paper]
    candidates = [(w, h), (h, w)] if board_mm[0] <= board_mm[1] else [(h, w), (w, h)]
    return next((p for p in candidates if _fits(board_mm, p)), None)


def _fits(board_mm: tuple[float, float], page: tuple[float, float]) -> bool:
    return (board_mm[0] <= page[0] - 2 * PAGE_MARGIN_MM + 1e-9
            and board_mm[1] <= page[1] - 2 * PAGE_MARGIN_MM - FOOTER_MM + 1e-9)


def _squares(board: Target) -> tuple[float, float]:
    """Width and height of the board in units of its ``unit_m``."""
    if board.squares is not None:
        return board.squares
    w_m, h_m = board.size_m
    return w_m / board.unit_m, h_m / board.unit_m


def largest_square_mm(board: Target, paper: str) -> float:
    """The largest square side, circle spacing or tag size (mm, rounded down to 0.5 mm) that fits the paper."""
    w, h = PAPER_SIZES_MM[paper]
    sx, sy = _squares(board)
    best = 0.0
    for pw, ph in ((w, h), (h, w)):
        best = max(best, min((pw - 2 * PAGE_MARGIN_MM) / sx, (ph - 2 * PAGE_MARGIN_MM - FOOTER_MM) / sy))
    return math.floor(best * 2.0) / 2.0


#: Papers tried in turn when none is named.
AUTO_PAPERS = ("A4", "A3")


def layout_page(board: Target, paper: str | None = None) -> PageLayout:
    """Lay the board, a scale bar and its caption out on one page of ``paper``.

    The page is portrait unless only landscape fits (or the board is wider than high
    and both fit). The board is centred horizontally; board and footer are centred
    vertically. Without a paper, the first of :data:`AUTO_PAPERS` that fits is used.

    Raises
    ------
    UsageError
        Unknown paper, or the board does not fit the paper (the message gives the
        largest square that would).
    """
    if paper is None:
        for name in AUTO_PAPERS:
            if _page_for(board, name) is not None:
                return layout_page(board, name)
        paper = AUTO_PAPERS[-1]
    if paper not in PAPER_SIZES_MM:
        raise UsageError(f"unknown paper {paper!r}: use one of {', '.join(PAPER_SIZES_MM)}")
    board_m = board.size_m
    board_mm = (board_m[0] * 1000.0, board_m[1] * 1000.0)
    page = _page_for(board, paper)
    if page is None:
        best = largest_square_mm(board, paper)
        what = board.describe() if board.squares is None else "{}x{} squares".format(*board.squares)
        raise UsageError(f"the board ({what}, {board_mm[0]:.1f} x {board_mm[1]:.1f} mm) does not fit {paper} paper "
                         f"with {PAGE_MARGIN_MM:g} mm margins and the scale bar: the largest {board.unit_name} that "
                         f"fits is {best:g} mm (pass a smaller {board.size_options} or a larger {option('paper')})")
    pw, ph = page
    x0 = (pw - board_mm[0]) / 2.0
    y0 = (ph - board_mm[1] - FOOTER_MM) / 2.0
    rects = [Rect(x0 + a * 1000.0, y0 + b * 1000.0, (c - a) * 1000.0, (d - b) * 1000.0)
             for a, b, c, d in board.black_rects_m()]
    # Scale bar: 100 mm (or the longest multiple of 10 mm that fits), 1.2 mm high, ticks above it.
    left = min(x0, PAGE_MARGIN_MM + 4.0)
    bar_len = 100.0 if pw - 2 * PAGE_MARGIN_MM >= 140.0 else 10.0 * math.floor((pw - 2 * PAGE_MARGIN_MM - 40.0) / 10.0)
    bar_y = y0 + board_mm[1] + 6.0
    tick_w = 0.3
    rects.append(Rect(left, bar_y, bar_len, 1.2))
    for k in range(round(bar_len / 10.0) + 1):
        height = 3.0 if k in (0, round(bar_len / 10.0)) or k % 5 == 0 else 1.5
        x = left + 10.0 * k - tick_w / 2.0
        x = min(max(x, left), left + bar_len - tick_w)  # end ticks flush with the bar's ends
        rects.append(Rect(x, bar_y - height, tick_w, height))
    texts = [
        TextLine(left + bar_len + 3.0, bar_y + 1.2, 3.0, f"{bar_len:g} mm"),
        TextLine(left, bar_y + 5.5, 2.5, board.caption()),
        TextLine(left, bar_y + 9.5, 2.5,
                 f"Print at actual size (100 %, no fit to page); the bar must measure {bar_len:g} mm, "
                 f"a {board.unit_name} {fmt_mm(board.unit_m)} mm."),
    ]
    return PageLayout(paper, (pw, ph), board, (x0, y0), rects, texts, bar_len, (left, bar_y))


def page_pixels(layout: PageLayout, dpi: int) -> tuple[int, int]:
    """(width, height) of the page raster at ``dpi``."""
    return round(layout.page_mm[0] / MM_PER_INCH * dpi), round(layout.page_mm[1] / MM_PER_INCH * dpi)


def rasterize(layout: PageLayout, dpi: int) -> NDArray[np.uint8]:
    """Grey page image (H, W) at ``dpi``: exact area coverage of the black rectangles, then text.

    Pixel (c, r) covers page x in ``[c, c + 1] * 25.4 / dpi`` mm (its centre at
    ``(c + 0.5) * 25.4 / dpi``).
    """
    width, height = page_pixels(layout, dpi)
    px_per_mm = dpi / MM_PER_INCH
    spans = [
        (pixel_coverage(r.x_mm * px_per_mm, (r.x_mm + r.w_mm) * px_per_mm, width),
         pixel_coverage(r.y_mm * px_per_mm, (r.y_mm + r.h_mm) * px_per_mm, height))
        for r in layout.rects
    ]
    # 512 rows at a time: an A3 page at 600 dpi needs no 280 MB float image
    image = rasterise_spans(spans, (height, width), np.float32, band=512)
    for text in layout.texts:
        _put_text(image, text, px_per_mm)
    return image


def _put_text(image: NDArray[np.uint8], text: TextLine, px_per_mm: float) -> None:
    font = cv2.FONT_HERSHEY_SIMPLEX
    (_, cap_px), _ = cv2.getTextSize("H", font, 1.0, 1)
    scale = text.size_mm * px_per_mm / cap_px
    thickness = max(1, round(scale * 1.6))
    (w_px, _), _ = cv2.getTextSize(text.text, font, scale, thickness)
    room = image.shape[1] - text.x_mm * px_per_mm - PAGE_MARGIN_MM * px_per_mm / 2
    if w_px > room > 0:  # shrink a line that would run off the page
        scale *= room / w_px
        thickness = max(1, round(scale * 1.6))
    origin = (round(text.x_mm * px_per_mm), round(text.y_mm * px_per_mm))
    cv2.putText(image, text.text, origin, font, scale, 0, thickness, cv2.LINE_AA)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bytes(image: NDArray[np.uint8], dpi: float, text: dict[str, str] | None = None) -> bytes:
    """PNG file of a grey 8-bit image with its resolution in the ``pHYs`` chunk.

    ``pHYs`` stores whole pixels per metre: ``round(dpi / 0.0254)`` (11811 for 300 dpi).
    ``text`` entries become ``tEXt`` chunks (Latin-1 keywords and values).
    """
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 2:
        raise ValueError(f"Expected a grey image with shape (H, W), got {img.shape}")
    height, width = img.shape
    raw = np.hstack([np.zeros((height, 1), dtype=np.uint8), img]).tobytes()  # filter type 0 per row
    ppm = round(dpi / 0.0254)
    out = [b"\x89PNG\r\n\x1a\n", _png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))]
    out.append(_png_chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)))
    for key, value in (text or {}).items():
        out.append(_png_chunk(b"tEXt", key.encode("latin-1") + b"\x00" + value.encode("latin-1", "replace")))
    out.append(_png_chunk(b"IDAT", zlib.compress(raw, 6)))
    out.append(_png_chunk(b"IEND", b""))
    return b"".join(out)


def png_dpi(data: bytes) -> float | None:
    """The DPI stored in a PNG's ``pHYs`` chunk (None when it has none or no metre unit)."""
    pos = 8
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        if kind == b"pHYs" and length == 9:
            ppx, _, unit = struct.unpack(">IIB", data[pos + 8 : pos + 17])
            return ppx * 0.0254 if unit == 1 else None
        if kind == b"IDAT":
            return None
        pos += 12 + length
    return None


def _num(value: float) -> str:
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return text if text not in ("-0", "") else "0"


def _xml_escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def svg_text(layout: PageLayout) -> str:
    """SVG document of the page: size in mm, 1 user unit = 1 mm.

    All black rectangles are one path (non-zero fill, all drawn clockwise), so
    touching cells are filled as one area without anti-aliasing seams.
    """
    w, h = layout.page_mm
    path = "".join(
        f"M{_num(r.x_mm)} {_num(r.y_mm)}h{_num(r.w_mm)}v{_num(r.h_mm)}h{_num(-r.w_mm)}z" for r in layout.rects
    )
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        (f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{_num(w)}mm" height="{_num(h)}mm" '
         f'viewBox="0 0 {_num(w)} {_num(h)}">'),
        f"<title>{_xml_escape(layout.texts[1].text)}</title>",
        f'<rect x="0" y="0" width="{_num(w)}" height="{_num(h)}" fill="#fff"/>',
        f'<path fill="#000" fill-rule="nonzero" d="{path}"/>',
    ]
    for t in layout.texts:
        # font-size is the em size; Helvetica's cap height is ~0.72 em
        lines.append(f'<text x="{_num(t.x_mm)}" y="{_num(t.y_mm)}" font-family="Helvetica, Arial, sans-serif" '
                     f'font-size="{_num(t.size_mm / 0.72)}" fill="#000">{_xml_escape(t.text)}</text>')
    lines.append("</svg>")
    return "\n".join(lines) + "\n"


PT_PER_MM = 72.0 / MM_PER_INCH


def _pdf_string(text: str) -> str:
    safe = text.encode("latin-1", "replace").decode("latin-1")
    return "(" + safe.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)") + ")"


def pdf_content(layout: PageLayout) -> str:
    """The page's content stream (uncompressed): millimetres with y down via one ``cm``."""
    _, h = layout.page_mm
    ops = [f"{PT_PER_MM:.9f} 0 0 {-PT_PER_MM:.9f} 0 {h * PT_PER_MM:.6f} cm", "0 g"]
    for r in layout.rects:
        ops.append(f"{_num(r.x_mm)} {_num(r.y_mm)} {_num(r.w_mm)} {_num(r.h_mm)} re")
    ops.append("f")
    for t in layout.texts:
        size = t.size_mm / 0.72
        # the text matrix flips y back so that glyphs stand upright in the y-down space
        ops.append(f"BT /F1 {_num(size)} Tf 1 0 0 -1 {_num(t.x_mm)} {_num(t.y_mm)} Tm {_pdf_string(t.text)} Tj ET")
    return "\n".join(ops) + "\n"


def pdf_bytes(layout: PageLayout) -> bytes:
    """A one-page PDF 1.4 file of the page, the page the size of the paper."""
    w_pt, h_pt = layout.page_mm[0] * PT_PER_MM, layout.page_mm[1] * PT_PER_MM
    content = zlib.compress(pdf_content(layout).encode("latin-1"), 9)
    title = _pdf_string(layout.texts[1].text)
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R /ViewerPreferences << /PrintScaling /None >> >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {w_pt:.4f} {h_pt:.4f}] "
         "/Resources << /Font << /F1 5 0 R >> >> /Contents 4 0 R >>").encode("latin-1"),
        f"<< /Length {len(content)} /Filter /FlateDecode >>\nstream\n".encode("latin-1") + content + b"\nendstream",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
        f"<< /Title {title} /Producer (handeye board create) >>".encode("latin-1"),
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for k, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{k} 0 obj\n".encode("latin-1") + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n".encode("latin-1")
    out += b"0000000000 65535 f \n"
    for off in offsets:
        out += f"{off:010d} 00000 n \n".encode("latin-1")
    out += (
        f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R /Info {len(objects)} 0 R >>\nstartxref\n{xref}\n%%EOF\n"
    ).encode("latin-1")
    return bytes(out)


def check_dpi(dpi: int) -> None:
    if not DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
        raise UsageError(f"{option('dpi')} must be between {DPI_RANGE[0]} and {DPI_RANGE[1]}, got {dpi}")


def write_page(path: str | os.PathLike[str], layout: PageLayout, dpi: int = 300) -> None:
    """Write the page as PNG, SVG or PDF, chosen by the file suffix, atomically."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".png":
        check_dpi(dpi)
        image = rasterize(layout, dpi)
        text = {
            "Title": layout.texts[1].text,
            "Description": (f"handeye board page, {layout.paper} {'landscape' if layout.landscape else 'portrait'}, "
                            f"{dpi} dpi: print at actual size; the scale bar is {layout.scale_bar_mm:g} mm"),
        }
        atomic_write_bytes(p, png_bytes(image, dpi, text))
    elif suffix == ".svg":
        atomic_write_text(p, svg_text(layout))
    elif suffix == ".pdf":
        atomic_write_bytes(p, pdf_bytes(layout))
    else:
        raise UsageError(f"{option('image_file')} {p}: the file name must end in .png, .svg or .pdf, "
                         f"got {suffix or 'no suffix'!r}")
