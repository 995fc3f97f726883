"""Delimited text tables: the rows of the CSV and whitespace files robot poses come in.

The pose tables (:mod:`handeye_cli.io.poses`), the robot recordings
(:mod:`handeye_cli.io.recordings`) and the capture's ``robot.csv``
(:mod:`handeye_cli.io.session_writer`) are read through these functions. A table is a
text file whose first row (the header) names the columns; fields are separated by
commas, semicolons, tabs or whitespace (sniffed from the header), and blank lines and
lines starting with ``#`` are skipped. The file is untrusted: it is read and decoded one
line at a time, so a bad line fails at once; a line longer than :data:`MAX_LINE_CHARS`
characters is refused before more of it is read. Every error is a
:class:`~handeye_cli.core.errors.PoseFileError` naming the file and the line.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator
from pathlib import Path

from handeye_cli.core.errors import PoseFileError
from handeye_cli.io.atomic import input_file_problem

#: Longest line read, characters (a ur_rtde recording of every field has about 2000 a line).
MAX_LINE_CHARS = 1 << 20


def iter_file_lines(fh: io.BufferedReader, path: Path, what: str) -> Iterator[tuple[int, str]]:
    """(line number, text) of each line, decoded one line at a time (errors name the line).

    Lines end where ``str.splitlines`` ends them; a line longer than
    :data:`MAX_LINE_CHARS` is refused before more of it is read.
    """
    line_no = 0
    first = True
    while True:
        raw = fh.readline(MAX_LINE_CHARS + 1)
        if not raw:
            return
        if len(raw) > MAX_LINE_CHARS and not raw.endswith(b"\n"):
            raise PoseFileError(f"{path}:{line_no + 1}: a line longer than {MAX_LINE_CHARS} characters: not a {what}")
        try:
            text = raw.decode("utf-8-sig" if first else "utf-8")
        except UnicodeDecodeError as err:
            raise PoseFileError(
                f"{path}:{line_no + 1}: the {what} is not UTF-8 text (byte {err.start + 1} of the line)"
            ) from err
        first = False
        for piece in text.splitlines() or [""]:
            line_no += 1
            yield line_no, piece


def iter_text_rows(path: Path, what: str, fh: io.BufferedReader) -> tuple[str | None, Iterator[tuple[int, list[str]]]]:
    """The delimiter and the rows ``(line number, fields)`` of a delimited text file open in ``fh``.

    The first row is the header. The delimiter is sniffed from the header: comma,
    semicolon, tab, else whitespace (returned as None). Blank and ``#`` lines are
    skipped; fields are stripped. Rows are read as they are asked for.

    Raises
    ------
    PoseFileError
        Empty file, a line too long, text that is not UTF-8, a field the CSV reader
        refuses (all naming the line).
    """
    lines = iter_file_lines(fh, path, what)
    header: tuple[int, str] | None = None
    for line_no, text in lines:
        if text.strip() and not text.lstrip().startswith("#"):
            header = (line_no, text)
            break
    if header is None:
        raise PoseFileError(f"{path}: the {what} is empty; expected a header row naming the columns")
    delim = sniff_delimiter(header[1])

    def rows() -> Iterator[tuple[int, list[str]]]:
        if delim is None:
            yield header[0], header[1].split()
            for line_no, text in lines:
                if text.strip() and not text.lstrip().startswith("#"):
                    yield line_no, text.split()
            return

        def csv_lines() -> Iterator[str]:
            yield header[1] + "\n"
            for _, text in lines:
                yield text + "\n"

        # csv handles quoted fields; line numbers stay right as long as no field spans lines
        reader = csv.reader(csv_lines(), delimiter=delim)
        while True:
            try:
                fields = next(reader)
            except StopIteration:
                return
            except csv.Error as err:
                raise PoseFileError(f"{path}:{header[0] - 1 + reader.line_num}: not a valid CSV row ({err})") from err
            line_no = header[0] - 1 + reader.line_num
            if fields and any(f.strip() for f in fields) and not fields[0].lstrip().startswith("#"):
                yield line_no, [f.strip() for f in fields]

    return delim, rows()


def read_text_rows(path: Path, what: str) -> tuple[list[tuple[int, list[str]]], str | None]:
    """All rows ``(line number, fields)`` of a delimited text file; see :func:`iter_text_rows`.

    Raises
    ------
    PoseFileError
        Missing, not a regular file, unreadable or empty file.
    """
    with open_table(path, what) as fh:
        delim, rows = iter_text_rows(path, what, fh)
        return list(rows), delim


def open_table(path: Path, what: str) -> io.BufferedReader:
    """The file opened to be read (as bytes: :func:`iter_file_lines` decodes it line by line).

    Raises
    ------
    PoseFileError
        Missing, not a regular file, or unreadable (the message names the ``what``).
    """
    problem = input_file_problem(path)
    if problem is not None:
        raise PoseFileError(f"{what} {path} {problem}")
    try:
        return open(path, "rb")
    except OSError as err:
        raise PoseFileError(f"{path}: cannot read the {what} ({err.strerror or err})") from err


def sniff_delimiter(header: str) -> str | None:
    """The field separator a header row uses: comma, semicolon, tab, else None (whitespace)."""
    return next((delim for delim in (",", ";", "\t") if delim in header), None)


def header_index(path: Path, line_no: int, header: list[str], lower: bool = True,
                 example: str = "") -> dict[str, int]:
    """Map column name -> index (names lower-cased); refuse a name given twice, and a first line of
    numbers (:func:`numbers_not_names`: the file has no header; ``example``: a header to suggest)."""
    if numbers_not_names(header):
        raise PoseFileError(f"{path}:{line_no}: the first line holds numbers, not column names: the file has no "
                            f"header; add one naming the columns{', e.g. ' + example if example else ''}")
    index: dict[str, int] = {}
    for k, raw in enumerate(header):
        name = raw.strip().strip('"').lower() if lower else raw.strip().strip('"')
        if name in index and name:
            raise PoseFileError(f"{path}:{line_no}: column {name!r} appears twice in the header "
                                f"(fields {index[name] + 1} and {k + 1})")
        index[name] = k
    return index


def numbers_not_names(header: list[str]) -> bool:
    """Whether a table's first line is a row of data: six or more fields that are numbers, at most one
    that is not (an image name)."""
    numbers = 0
    for name in header:
        try:
            float(name)
        except ValueError:
            continue
        numbers += 1
    return numbers >= 6 and len(header) - numbers <= 1


def field_value(path: Path | str, line_no: int, fields: list[str], idx: int, name: str, ncols: int) -> float:
    """The float in column ``name`` (0-based ``idx``) of a row, with file:line:column errors."""
    if idx >= len(fields) or fields[idx] == "":
        raise PoseFileError(
            f"{path}:{line_no}: column '{name}' is empty (field {idx + 1}; the row has {len(fields)} of "
            f"{ncols} fields)"
        )
    text = fields[idx]
    try:
        value = float(text)
    except ValueError as err:
        raise PoseFileError(
            f"{path}:{line_no}: column '{name}': {shortened(text)!r} is not a number (field {idx + 1})"
            + (f": a decimal comma; write the file's decimals with a point ({text.strip().replace(',', '.')}), "
               "as a spreadsheet in an English locale exports them" if _decimal_comma(text) else "")
        ) from err
    if not math.isfinite(value):
        raise PoseFileError(
            f"{path}:{line_no}: column '{name}' is {shortened(text)} (field {idx + 1}); every value must be finite"
        )
    return value


def _decimal_comma(text: str) -> bool:
    """Whether ``text`` is a number written with a decimal comma (``-0,392``), as spreadsheets in
    many locales export them (the fields then split on ``;``)."""
    digits = text.strip().lstrip("+-")
    whole, comma, fraction = digits.partition(",")
    return bool(comma) and whole.isdigit() and fraction.isdigit() and whole.isascii() and fraction.isascii()


def shortened(text: str, limit: int = 40) -> str:
    """``text`` cut to ``limit`` characters for a message ("1234567...(5000 characters)")."""
    return text if len(text) <= limit else f"{text[:limit]}...({len(text)} characters)"
