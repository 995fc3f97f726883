"""UR RTDE recordings: robot poses over a whole session, on the controller's clock.

Formats, all read by header name, never by column position:

``ur-rtde``
    ``RTDEReceiveInterface.startFileRecording`` of the ur_rtde library: comma-separated,
    header ``timestamp,actual_TCP_pose_0,...,actual_TCP_pose_5,...`` (vectors split into
    ``name_0..name_5``, or ``name_0..name_2`` for 3-vectors; scalars plain), doubles with
    6 decimals. Rows are written by their own thread on their own period, so a package
    may be written twice (a repeated ``timestamp``) or never (a skipped period), and one
    row may mix values of two consecutive packages. With no variable list it holds ~157
    columns.
``record``
    Universal Robots' RTDE client ``examples/record.py`` (``rtde/csv_writer.py``): the
    same header naming, space-separated, full-precision floats (Python ``str``), booleans
    as ``True``/``False``. The default column set depends on its
    ``record_configuration.xml``.
``record-binary``
    ``record.py --binary`` (``rtde/csv_binary_writer.py``): line 1 the column names and
    line 2 their types (``DOUBLE``, ``INT32``, ``UINT32``, ``UINT64``, ``UINT8``,
    ``BOOL``, one per column; a ``VECTOR6D`` is 6 ``DOUBLE``), space-separated, each line
    ending in ``\\n``; then the data packages' payloads back to back: per record the
    columns in order, big-endian (``>d``, ``>i``, ``>I``, ``>Q``, ``>B``, ``?``), no separator.

``timestamp`` is the controller time in seconds since it started (not Unix time). The
pose field is ``actual_TCP_pose`` (measured) or ``target_TCP_pose`` (commanded): UR's
``gripper2base``, metres and rotation vector. ``actual_TCP_speed``, when recorded, gives
the TCP speed for rejecting images taken during motion.

Repeated rows (same ``timestamp`` as the row before) are dropped, keeping the first. A
repeat whose values differ from the kept row caught the next package half-written; such
rows are counted (``mixed_rows``). Mixing matters only while the arm moves (it shifts a
pose by one period's motion), and images taken then are left out anyway. A last row
without a line end or a truncated last record (a recording cut off) is dropped with a
note; any other malformed row is an error naming the file, the line and the column.

Files are read a line (or a block of records) at a time and at most
:data:`handeye_cli.io.poses.MAX_LOG_ROWS` rows are kept, so memory grows with the
columns used, not with the file.
"""

from __future__ import annotations

import math
import os
from array import array
from dataclasses import field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import PoseFileError, UsageError, option
from handeye_cli.core.geometry import transform_from_pose_rotvec
from handeye_cli.core.records import record
from handeye_cli.io.atomic import input_file_problem
from handeye_cli.io.poses import MAX_LOG_ROWS, check_position_units
from handeye_cli.io.tables import MAX_LINE_CHARS, iter_file_lines, sniff_delimiter

if TYPE_CHECKING:
    from handeye_cli.core.timesync import PoseTrack

POSE_FIELDS = ("actual_TCP_pose", "target_TCP_pose")
RECORDING_FORMATS = ("ur-rtde", "record", "record-binary")
SPEED_FIELD = "actual_TCP_speed"

#: record.py --binary column types: numpy big-endian dtype of each.
BINARY_TYPES = {"DOUBLE": ">f8", "INT32": ">i4", "UINT32": ">u4", "INT64": ">i8", "UINT64": ">u8", "UINT8": "u1",
                "BOOL": "?"}


@record
class PoseRecording:
    """Robot poses recorded over a session.

    Attributes
    ----------
    track : the poses over time (:class:`handeye_cli.core.timesync.PoseTrack`): controller
        timestamps (M,), ``gripper2base`` (M, 4, 4), ``actual_TCP_speed`` (M, 6) or None,
        and the line (text) or record (binary) number of each kept sample.
    source : the file.
    format : one of :data:`RECORDING_FORMATS` (or ``"csv"`` for a plain pose log).
    pose_field : the column group the poses came from.
    rows_read : data rows (or records) in the file.
    repeated_rows : rows dropped because they repeated the previous row's timestamp.
    mixed_rows : of those, rows whose values differed from the kept one (a row that
        caught the next package half-written).
    missing_samples : sample periods with no row (gaps between distinct timestamps).
    notes : things the user should know.
    """

    track: PoseTrack
    source: str
    format: str
    pose_field: str
    rows_read: int
    repeated_rows: int = 0
    mixed_rows: int = 0
    missing_samples: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def timestamps_s(self) -> NDArray[np.float64]:
        """(M,) controller time of each kept sample, seconds."""
        return self.track.times_s

    @property
    def gripper2base(self) -> NDArray[np.float64]:
        """(M, 4, 4) TCP pose in the base frame at each sample."""
        return self.track.gripper2base

    @property
    def tcp_speed(self) -> NDArray[np.float64] | None:
        """(M, 6) ``actual_TCP_speed`` (m/s, rad/s) or None when not recorded."""
        return self.track.tcp_speed

    @property
    def period_s(self) -> float:
        return self.track.period_s

    def summary(self) -> str:
        """One line: what was read."""
        t0, t1 = self.track.span_s
        text = (f"{self.source}: {self.format} recording, {self.pose_field}, {len(self.track.times_s)} samples "
                f"{t0:.3f}..{t1:.3f} s (controller clock), period {self.period_s * 1000:.1f} ms")
        extra = []
        if self.repeated_rows:
            extra.append(f"{self.repeated_rows} repeated rows dropped")
        if self.missing_samples:
            extra.append(f"{self.missing_samples} periods without a row")
        if self.tcp_speed is None:
            extra.append("no actual_TCP_speed: speeds from the pose derivative")
        return text + ("; " + ", ".join(extra) if extra else "")


def sniff_recording(path: str | os.PathLike[str]) -> str | None:
    """The recording format of a file, or None when it is not an RTDE recording.

    A recording has a ``timestamp`` column and ``<field>_0`` columns; a binary one has a
    second line made of type names only.
    """
    p = Path(path)
    if input_file_problem(p) is not None:  # a FIFO or device would block: not a recording
        return None
    try:
        with open(p, "rb") as fh:
            head = fh.read(65536)
    except OSError:
        return None
    lines = head.split(b"\n", 2)
    try:
        first = lines[0].decode("ascii").strip()
    except UnicodeDecodeError:
        return None
    names = first.replace(",", " ").replace(";", " ").replace("\t", " ").split()
    lower = {n.lower() for n in names}
    if "timestamp" not in lower or not any(n.endswith("_0") for n in lower):
        return None
    if len(lines) > 1:
        try:
            second = lines[1].decode("ascii").split()
        except UnicodeDecodeError:
            second = []
        if second and all(tok in BINARY_TYPES for tok in second):
            return "record-binary"
    return "ur-rtde" if "," in first else "record"


def _columns(path: Path, line_no: int, header: list[str], pose_field: str) -> tuple[int, list[int], list[int] | None]:
    """Indices of timestamp, the 6 pose columns and the 6 speed columns (or None)."""
    lower: dict[str, int] = {}
    for k, name in enumerate(header):
        key = name.strip().lower()
        if key in lower:
            raise PoseFileError(f"{path}:{line_no}: column {name!r} appears twice in the header "
                                f"(fields {lower[key] + 1} and {k + 1})")
        lower[key] = k
    if "timestamp" not in lower:
        raise PoseFileError(f"{path}:{line_no}: no 'timestamp' column in the header: not an RTDE recording")
    pose_cols = [f"{pose_field}_{i}".lower() for i in range(6)]
    missing = [c for c in pose_cols if c not in lower]
    if missing:
        present = [f for f in POSE_FIELDS if all(f"{f}_{i}".lower() in lower for i in range(6))]
        hint = (
            f"the file has {', '.join(present)}: pass {option('pose_field', present[0])}"
            if present
            else "record actual_TCP_pose (ur_rtde: RTDEReceiveInterface(host, 125, ['timestamp', 'actual_TCP_pose', "
            "'actual_TCP_speed']))"
        )
        raise PoseFileError(
            f"{path}:{line_no}: no column(s) "
            f"{', '.join(f'{pose_field}_{i}' for i in range(6) if pose_cols[i] in missing)} in the header; {hint}"
        )
    speed_cols = [f"{SPEED_FIELD}_{i}".lower() for i in range(6)]
    speed = [lower[c] for c in speed_cols] if all(c in lower for c in speed_cols) else None
    return lower["timestamp"], [lower[c] for c in pose_cols], speed


#: A reader's timestamps (M,), poses (M, 6), speeds (M, 6) or None, line or record numbers (M,), rows read, notes.
_Rows = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.int64], int, list[str]]


def read_recording(
    path: str | os.PathLike[str], pose_field: str = "actual_TCP_pose", format: str = "auto"
) -> PoseRecording:
    """Read an RTDE recording (``ur-rtde``, ``record`` text or ``record-binary``).

    Parameters
    ----------
    pose_field : ``"actual_TCP_pose"`` or ``"target_TCP_pose"``.
    format : ``"auto"`` (sniffed), ``"ur-rtde"``, ``"record"`` (text or binary) or ``"record-binary"``.

    Raises
    ------
    PoseFileError
        Unreadable or malformed file (file, line and column), no pose columns,
        timestamps going back, fewer than 2 samples, positions in millimetres.
    UsageError
        Unknown ``pose_field`` or ``format``.
    """
    if pose_field not in POSE_FIELDS:
        raise UsageError(f"{option('pose_field')} must be one of {', '.join(POSE_FIELDS)}, got {pose_field!r}")
    if format not in ("auto", "record", *RECORDING_FORMATS):
        raise UsageError(f"recording format must be auto, ur-rtde, record or record-binary, got {format!r}")
    p = Path(path)
    problem = input_file_problem(p)
    if problem is not None:
        raise PoseFileError(f"robot recording {p} {problem}")
    sniffed = sniff_recording(p)
    if format == "auto" and sniffed is None:
        raise PoseFileError(f"{p}:1: not an RTDE recording: the header needs a 'timestamp' column and vector columns "
                            f"such as {pose_field}_0..{pose_field}_5")
    if format == "auto":
        fmt = str(sniffed)
    elif format == "record":
        fmt = "record-binary" if sniffed == "record-binary" else "record"
    else:
        fmt = format
    if fmt == "record-binary":
        times, poses, speed, lines, rows_read, notes = _read_binary(p, pose_field)
    else:
        times, poses, speed, lines, rows_read, notes = _read_text(p, pose_field)
    return _build(p, fmt, pose_field, times, poses, speed, lines, rows_read, notes)


def _read_text(path: Path, pose_field: str) -> _Rows:
    try:
        fh = open(path, "rb")
    except OSError as err:
        raise PoseFileError(f"{path}: cannot read the recording as text ({err.strerror or err})") from err
    with fh:
        lines = iter_file_lines(fh, path, "recording")
        first = next(((n, text) for n, text in lines if text.strip()), None)
        if first is None:
            raise PoseFileError(f"{path}: the recording is empty")
        header_no, header_line = first
        delim = sniff_delimiter(header_line)
        header = header_line.split(delim) if delim else header_line.split()
        ts_idx, pose_idx, speed_idx = _columns(path, header_no, header, pose_field)
        wanted = [ts_idx, *pose_idx, *(speed_idx or [])]
        names = ["timestamp", *(f"{pose_field}_{i}" for i in range(6))]
        if speed_idx:
            names += [f"{SPEED_FIELD}_{i}" for i in range(6)]
        ncols = len(header)
        values = array("d")
        line_numbers = array("q")

        def parse(line_no: int, line: str) -> None:
            fields = line.split(delim) if delim else line.split()
            if len(fields) != ncols:
                raise PoseFileError(f"{path}:{line_no}: the row has {len(fields)} fields, the header has {ncols}: "
                                    "a damaged recording, or two recordings with different columns in one file")
            try:
                row = [float(fields[idx]) for idx in wanted]
            except ValueError:
                for idx, name in zip(wanted, names):
                    try:
                        float(fields[idx])
                    except ValueError as err:
                        shown = fields[idx].strip()[:40]
                        raise PoseFileError(
                            f"{path}:{line_no}: column '{name}' (field {idx + 1}): {shown!r} is not a number"
                        ) from err
                raise  # pragma: no cover - one of the fields failed above
            for j, value in enumerate(row):
                if not math.isfinite(value):
                    raise PoseFileError(f"{path}:{line_no}: column '{names[j]}' (field {wanted[j] + 1}) is "
                                        f"{fields[wanted[j]].strip()[:40]}; values must be finite")
            values.extend(row)
            line_numbers.append(line_no)

        # One row of look-ahead: the last row is only parsed once the file is known to end
        # with a line end (a recording cut off mid-row drops that row with a note).
        pending: tuple[int, str] | None = None
        for line_no, text in lines:
            if not text.strip():
                continue
            if pending is not None:
                parse(*pending)
                if len(line_numbers) >= MAX_LOG_ROWS:
                    raise PoseFileError(f"{path}:{line_no}: more than {MAX_LOG_ROWS} rows, the most handeye reads from "
                                        "a recording (cut it to the calibration)")
            pending = (line_no, text)
        notes: list[str] = []
        if pending is not None:
            fh.seek(-1, os.SEEK_END)
            if fh.read(1) in (b"\n", b"\r"):
                parse(*pending)
            else:
                notes.append(f"{path}:{pending[0]}: the last row has no line end (recording cut off?): ignored")
    kept = len(line_numbers)
    table = np.frombuffer(values, dtype=float).reshape(kept, len(wanted)).copy()
    speed = table[:, 7:13] if speed_idx else None
    lines_arr = np.frombuffer(line_numbers, dtype=np.int64).copy()
    return table[:, 0], table[:, 1:7], speed, lines_arr, kept + len(notes), notes


def _read_binary(path: Path, pose_field: str) -> _Rows:
    try:
        fh = open(path, "rb")
    except OSError as err:
        raise PoseFileError(f"{path}: cannot read the recording ({err.strerror or err})") from err
    with fh:
        first = fh.readline(MAX_LINE_CHARS + 1)
        second = fh.readline(MAX_LINE_CHARS + 1) if first.endswith(b"\n") else b""
        if not first.endswith(b"\n") or not second.endswith(b"\n"):
            raise PoseFileError(f"{path}: a binary record.py file needs a line of names and a line of types")
        try:
            header = first[:-1].decode("ascii").split()
            types = second[:-1].decode("ascii").split()
        except UnicodeDecodeError as err:
            raise PoseFileError(f"{path}:1: the header lines are not ASCII text ({err})") from err
        if len(types) != len(header):
            raise PoseFileError(f"{path}:2: {len(types)} types for {len(header)} column names on line 1")
        for k, tname in enumerate(types):
            if tname not in BINARY_TYPES:
                raise PoseFileError(f"{path}:2: column '{header[k]}' (field {k + 1}) has unknown type {tname[:40]!r}; "
                                    f"expected one of {', '.join(BINARY_TYPES)}")
        ts_idx, pose_idx, speed_idx = _columns(path, 1, header, pose_field)
        dtype = np.dtype([(f"f{k}", BINARY_TYPES[t]) for k, t in enumerate(types)])
        start = len(first) + len(second)
        payload_size = os.fstat(fh.fileno()).st_size - start
        n_records, rest = divmod(payload_size, dtype.itemsize)
        notes: list[str] = []
        if rest:
            notes.append(
                f"{path}: the last record is cut off ({rest} of {dtype.itemsize} bytes, recording interrupted?): "
                "ignored"
            )
        if n_records == 0:
            raise PoseFileError(f"{path}: no complete records after the two header lines ({payload_size} bytes)")
        if n_records > MAX_LOG_ROWS:
            raise PoseFileError(f"{path}: {n_records} records, more than the {MAX_LOG_ROWS} handeye reads from a "
                                "recording (cut it to the calibration)")
        cols = [ts_idx, *pose_idx, *(speed_idx or [])]
        values = np.empty((n_records, len(cols)))
        block = max(1, (16 << 20) // dtype.itemsize)  # read 16 MB of records at a time
        for at in range(0, n_records, block):
            records = np.fromfile(fh, dtype=dtype, count=min(block, n_records - at))
            if len(records) == 0:  # pragma: no cover - the file shrank while being read
                raise PoseFileError(f"{path}: the file changed while it was read")
            values[at : at + len(records)] = np.stack([records[f"f{c}"].astype(float) for c in cols], axis=1)
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        r, j = (int(v) for v in bad[0])
        byte = start + r * dtype.itemsize + dtype.fields[f"f{cols[j]}"][1]  # type: ignore[index]
        raise PoseFileError(
            f"{path}: record {r + 1} (byte {byte}), column '{header[cols[j]]}' is {values[r, j]}; values must be finite"
        )
    speed = values[:, 7:13] if speed_idx else None
    return values[:, 0], values[:, 1:7], speed, np.arange(1, n_records + 1, dtype=np.int64), n_records, notes


def _build(
    path: Path, fmt: str, pose_field: str, times: NDArray[np.float64], poses: NDArray[np.float64],
    speed: NDArray[np.float64] | None, lines: NDArray[np.int64], rows_read: int, notes: list[str]
) -> PoseRecording:
    from handeye_cli.core.timesync import MAX_GAP_PERIODS, PoseTrack  # not at import: sniffing needs neither

    unit = "line" if fmt != "record-binary" else "record"
    if len(times) < 2:
        raise PoseFileError(f"{path}: {len(times)} data rows: a recording needs at least 2")
    back = np.flatnonzero(np.diff(times) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise PoseFileError(f"{path}:{lines[k]}: timestamp goes back from {times[k - 1]:.6f} s ({unit} {lines[k - 1]}) "
                            f"to {times[k]:.6f} s: two recordings in one file or a controller restart; split the file")
    repeat = np.r_[False, np.diff(times) == 0]
    values = np.c_[poses, speed] if speed is not None else poses
    # a repeated row whose values differ from the row kept for that timestamp
    first_of_group = np.maximum.accumulate(np.where(~repeat, np.arange(len(times)), 0))
    mixed = int(np.sum(repeat & np.any(values != values[first_of_group], axis=1)))
    keep = ~repeat
    times, poses, lines = times[keep], poses[keep], lines[keep]
    speed = speed[keep] if speed is not None else None
    if len(times) < 2:
        raise PoseFileError(f"{path}: every row has the same timestamp {times[0]}: not a recording over time")
    check_position_units(poses[:, :3], str(path), "m", [int(v) for v in lines], [f"{pose_field}_{i}" for i in range(3)],
                         unit)
    norms = np.linalg.norm(poses[:, 3:], axis=1)
    if norms.max() > 2 * math.pi + 1e-6:
        k = int(np.argmax(norms))
        raise PoseFileError(f"{path}:{lines[k]}: {pose_field} rotation vector of {norms[k]:.4g} rad: not a UR TCP pose "
                            "(rotation vector, radians)")
    dt = np.diff(times)
    period = float(np.median(dt))
    steps = np.rint(dt / period)
    missing = int(np.sum(np.clip(steps - 1, 0, None)))
    big = np.flatnonzero(dt > MAX_GAP_PERIODS * period)
    if big.size:
        k = int(big[np.argmax(dt[big])])
        notes.append(f"{path}: {big.size} gap(s) longer than {MAX_GAP_PERIODS:g} periods in the recording, the "
                     f"longest {dt[k]:.3f} s ({unit}s {lines[k]}..{lines[k + 1]}); a gap with the same pose on both "
                     "sides counts as still, images in the others get no pose")
    track = PoseTrack(times, transform_from_pose_rotvec(poses), speed, lines)
    return PoseRecording(track=track, source=str(path), format=fmt, pose_field=pose_field, rows_read=rows_read,
                         repeated_rows=int(repeat.sum()), mixed_rows=mixed, missing_samples=missing, notes=notes)


def recording_from_table(
    source: str, times_s: NDArray[np.float64], gripper2base: NDArray[np.float64], lines: list[int]
) -> PoseRecording:
    """A plain pose log with a time column as a recording (format ``"csv"``).

    Raises
    ------
    PoseFileError
        Times going back or fewer than 2 distinct times (naming the line).
    """
    from handeye_cli.core.timesync import PoseTrack  # not at import: sniffing needs none of it

    t = np.asarray(times_s, dtype=float)
    line_arr = np.asarray(lines, dtype=np.int64)
    order_bad = np.flatnonzero(np.diff(t) < 0)
    if order_bad.size:
        k = int(order_bad[0]) + 1
        raise PoseFileError(f"{source}:{line_arr[k]}: time goes back from {t[k - 1]:.6f} to {t[k]:.6f} s "
                            f"(line {line_arr[k - 1]}): sort the pose log by time")
    keep = np.r_[True, np.diff(t) > 0]
    if keep.sum() < 2:
        raise PoseFileError(f"{source}: fewer than 2 distinct times: cannot match poses to images by time")
    track = PoseTrack(t[keep], np.asarray(gripper2base)[keep], None, line_arr[keep])
    return PoseRecording(track, source, "csv", "pose columns", len(t), repeated_rows=int((~keep).sum()))
