"""Device cameras behind an SDK: one module per backend, one entry per backend in :data:`BACKENDS`.

A camera source ``NAME:TARGET`` whose ``NAME`` is a key of :data:`BACKENDS` (``basler``,
``realsense``, ``genicam``) is opened by that backend's module, which the ``extra`` of
the same name installs. Every backend module defines

``open_camera(target, options) -> DeviceCamera``
    open the device ``target`` names (a serial, a recording, a producer file) with
    ``options`` (``[(KEY, VALUE), ...]``, set before the first frame), and start its frames;
``list_cameras() -> list[CameraInfo]``
    the devices the SDK sees now.

A :class:`DeviceCamera` is read like OpenCV's ``VideoCapture`` by the frame thread of
:class:`handeye_cli.capture.camera.CameraSource` (``read()`` returns ``(ok, image)``
within its own grab timeout, ``release()`` closes), which keeps only the newest frame
and stamps it with the host's clocks when it is read: a sample only ever uses frames
read after the arm is known to be still, whatever the SDK buffers (every backend asks
its SDK for the newest frame, not for a queue of old ones).

A device that knows its intrinsics (a RealSense's factory calibration of the stream
profile in use) gives them as :attr:`DeviceCamera.intrinsics`; :func:`session_notes`
writes them to the session as ``camera.yaml``.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, Metavar, MissingExtraError, UsageError, option
from handeye_cli.core.records import record

#: Seconds one ``read()`` waits for a frame before it returns ``(False, None)`` (the frame
#: thread gives up after 2 s of failed reads).
GRAB_TIMEOUT_S = 1.0


class DeviceCameraError(DataError):
    """A device camera could not be opened or stopped delivering frames (exit status 1)."""


@record
class Backend:
    """One camera backend.

    Attributes
    ----------
    name : the source prefix (``basler`` in ``basler:SERIAL``), also the name of the ``handeye-cli`` extra that
        installs the SDK.
    module : the module that implements it.
    provides : what the extra installs, for the missing-extra error.
    syntax : how a source of this backend is written.
    """

    name: str
    module: str
    provides: str
    syntax: str

    def load(self) -> ModuleType:
        """The backend's module (it imports its SDK only when a camera is opened or listed)."""
        return importlib.import_module(self.module)


BACKENDS: dict[str, Backend] = {b.name: b for b in (
    Backend("basler", "handeye_cli.capture.cameras.basler", "pypylon, Basler's pylon SDK", "basler[:SERIAL]"),
    Backend("realsense", "handeye_cli.capture.cameras.realsense", "pyrealsense2, Intel's RealSense SDK",
            "realsense[:SERIAL or :RECORDING.db3/.bag]"),
    Backend("genicam", "handeye_cli.capture.cameras.genicam", "harvesters, a GenTL consumer",
            "genicam:PRODUCER.cti[:SERIAL]"),
)}


@record
class CameraInfo:
    """A camera a backend sees.

    Attributes
    ----------
    source : the camera source that opens it (``basler:0815-0000``).
    model : vendor and model as the device names them.
    serial : its serial number.
    resolutions : image sizes it offers (``1920x1080``), as far as the SDK says.
    note : anything else worth knowing (in use, emulated, playback).
    """

    source: str
    model: str
    serial: str
    resolutions: tuple[str, ...] = ()
    note: str = ""


@record
class DeviceIntrinsics:
    """Intrinsics a device reports, and where they came from (written into camera.yaml)."""

    camera: CameraIntrinsics
    origin: str


@record(frozen=False)
class DeviceCamera:
    """An open device camera, read by :class:`~handeye_cli.capture.camera.CameraSource`'s frame thread.

    Backends fill the attributes and override :meth:`grab` and :meth:`close`.

    Attributes
    ----------
    source : the camera source as given.
    label : what the device is (``Basler acA1920-40uc (serial 1234)``).
    info : facts about the device and its settings for session.yaml.
    intrinsics : the device's own intrinsics of the stream in use, or None.
    no_intrinsics_reason : why there are none (shown with a pointer to handeye intrinsics).
    """

    source: str
    label: str
    info: dict[str, Any] = field(default_factory=dict)
    intrinsics: DeviceIntrinsics | None = None
    no_intrinsics_reason: str = "the device reports no intrinsics"

    def grab(self) -> NDArray[np.uint8] | None:
        """The next frame (BGR (H, W, 3) or grey (H, W) uint8), or None after :data:`GRAB_TIMEOUT_S`."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop the frames and release the device."""

    def read(self) -> tuple[bool, NDArray[np.uint8] | None]:
        """``VideoCapture.read``'s contract: ``(True, image)`` or ``(False, None)``."""
        image = self.grab()
        return image is not None, image

    def release(self) -> None:
        self.close()


def backend_of(source: str) -> Backend | None:
    """The backend a camera source names (``basler:1234`` -> basler), None for OpenCV's sources."""
    name = source.strip().split(":", 1)[0].lower()
    return BACKENDS.get(name)


def import_sdk(backend: Backend, module: str) -> ModuleType:
    """Import the SDK module ``module`` of ``backend``.

    Raises
    ------
    MissingExtraError
        The SDK is not installed (the extra is missing), or installed but not importable.
    """
    try:
        return importlib.import_module(module)
    except ImportError as err:
        top = module.split(".")[0]
        absent = isinstance(err, ModuleNotFoundError) and (err.name or "").split(".")[0] == top
        raise MissingExtraError(backend.name, f"camera {backend.syntax}", backend.provides,
                                None if absent else " ".join(str(err).split())) from err


def parse_options(options: Sequence[str]) -> list[tuple[str, str]]:
    """``["ExposureTime=5000", ...]`` -> ``[("ExposureTime", "5000"), ...]``.

    Raises
    ------
    UsageError
        An option that is not ``KEY=VALUE`` with a non-empty KEY.
    """
    pairs = []
    for text in options:
        key, sep, value = text.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"camera option {text!r} is not KEY=VALUE: give it as "
                             f"{option('camera_option', Metavar('ExposureTime=5000'))}")
        pairs.append((key.strip(), value.strip()))
    return pairs


def open_device_camera(source: str, options: Sequence[str] = ()) -> DeviceCamera:
    """Open the device camera ``source`` names (``basler:SERIAL``...), with ``options`` set.

    Raises
    ------
    MissingExtraError
        The backend's SDK is not installed.
    UsageError
        Bad options (unknown key, value out of the device's range).
    DeviceCameraError
        No such device, or it cannot be opened.
    """
    backend = backend_of(source)
    if backend is None:
        raise UsageError(f"camera source {source!r} names no camera backend ({', '.join(BACKENDS)})")
    target = source.strip().split(":", 1)[1] if ":" in source else ""
    opened: DeviceCamera = backend.load().open_camera(target.strip(), parse_options(options))
    return opened


@record
class BackendListing:
    """What one backend sees: its cameras, or why it cannot look (its extra is missing).

    Attributes
    ----------
    backend : the backend.
    cameras : the cameras it sees (empty when it cannot look).
    missing : the missing-extra message, or None when the SDK is installed.
    """

    backend: Backend
    cameras: tuple[CameraInfo, ...] = ()
    missing: str | None = None


def list_all_cameras() -> list[BackendListing]:
    """Every backend with the cameras it sees, or the message saying which extra installs it."""
    out = []
    for backend in BACKENDS.values():
        try:
            out.append(BackendListing(backend, tuple(backend.load().list_cameras())))
        except MissingExtraError as err:
            out.append(BackendListing(backend, missing=str(err)))
    return out


def session_notes(device: DeviceCamera, session_root: Path) -> list[str]:
    """Write the device's intrinsics into the session as camera.yaml; the lines saying what was done.

    A session that has a camera.yaml already keeps it (a resumed session, or the user's own
    calibration): a note says whether the device's intrinsics agree with it. A device
    without intrinsics gets a note pointing to ``handeye intrinsics``.
    """
    from handeye_cli.io.camera_file import load_camera, write_camera

    path = session_root / "camera.yaml"
    if device.intrinsics is None:
        if path.is_file():
            return []
        return [f"note: {device.no_intrinsics_reason}: calibrate the camera with handeye intrinsics and put its "
                "camera.yaml into the session, or solve calibrates the intrinsics from the session's images"]
    found = device.intrinsics
    if path.is_file():
        try:
            same = _same_intrinsics(load_camera(path), found.camera)
        except DataError:
            same = False
        if same:
            return []
        return [f"note: {path} is kept; it differs from the {found.origin} (remove it to use those)"]
    write_camera(path, found.camera, comment=f"intrinsics: {found.origin}, written by handeye capture")
    return [f"camera.yaml: {found.origin}"]


def _same_intrinsics(a: CameraIntrinsics, b: CameraIntrinsics) -> bool:
    """Equal to the float32 precision devices report them in."""
    d_a, d_b = np.ravel(a.dist_coeffs), np.ravel(b.dist_coeffs)
    n = max(len(d_a), len(d_b))
    d_a, d_b = np.pad(d_a, (0, n - len(d_a))), np.pad(d_b, (0, n - len(d_b)))
    return (a.image_size == b.image_size and np.allclose(a.camera_matrix, b.camera_matrix, rtol=1e-6, atol=1e-9)
            and np.allclose(d_a, d_b, rtol=1e-6, atol=1e-9))


def feature_error(source: str, key: str, problem: str) -> UsageError:
    """A camera option the device refuses, as one line."""
    return UsageError(f"camera {source}: cannot set {key}: {problem}")


_TRUE, _FALSE = ("true", "1", "on"), ("false", "0", "off")


@record
class FeatureLimits:
    """What a device reports a feature may be set to: an integer or float feature's range
    (``low``, ``high``, ``unit``), an enumeration's ``entries``."""

    low: float = 0.0
    high: float = 0.0
    unit: str = ""
    entries: Sequence[str] = ()


def feature_value(source: str, key: str, text: str, kind: str, limits: FeatureLimits = FeatureLimits()) -> Any:
    """The value a GenICam feature of ``kind`` is set to from the option text, checked as the device reports.

    Parameters
    ----------
    source, key : the camera and the feature (for the message).
    text : the option's value as typed.
    kind : ``enumeration``, ``integer``, ``float``, ``boolean`` or ``string`` (anything else cannot be set).
    limits : the feature's range or entries, as the device reports them.

    Raises
    ------
    UsageError
        The text is not a value of that kind, or is outside the range or the entries.
    """
    low, high, unit, entries = limits.low, limits.high, limits.unit, limits.entries
    if kind == "enumeration":
        if text not in entries:
            raise feature_error(source, key, f"{text!r} is not one of {', '.join(entries)}")
        return text
    if kind in ("integer", "float"):
        try:
            number = float(text)
        except ValueError:
            raise feature_error(source, key, f"{text!r} is not a number") from None
        whole = kind == "integer"
        if not np.isfinite(number) or (whole and number != int(number)):
            raise feature_error(source, key, f"{text!r} is not a {'whole ' if whole else ''}number")
        if not low <= number <= high:
            shown_unit = f" {unit}" if unit else ""
            raise feature_error(source, key, f"{text} is outside the camera's range {low:g} to {high:g}{shown_unit}")
        return int(number) if whole else number
    if kind == "boolean":
        if text.lower() not in _TRUE + _FALSE:
            raise feature_error(source, key, f"{text!r} is not true or false")
        return text.lower() in _TRUE
    if kind == "string":
        return text
    raise feature_error(source, key, "only number, choice, switch and text features can be set")
