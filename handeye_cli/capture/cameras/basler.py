"""Basler cameras through pypylon (the ``basler`` extra): camera source ``basler[:SERIAL]``.

``basler`` opens the first Basler camera found, ``basler:SERIAL`` the one with that
serial number. Cameras are looked for on USB3 and GigE (``BaslerUsb``, ``BaslerGigE``);
with ``PYLON_CAMEMU=N`` set (pylon's camera emulation: N emulated cameras, serials
``0815-0000``...) only the emulated cameras are, so no GigE discovery is sent.

Options (``KEY=VALUE``) are features of the camera's node map, by their own names
(``ExposureTime=5000``, ``Gain=3``, ``Width=1280``, ``AcquisitionFrameRate=10``,
``PixelFormat=BayerRG8``); each is checked against the range and entries the camera
reports, in the order given, before grabbing starts.

Frames: pylon's ``LatestImageOnly`` strategy (a retrieved frame is the newest the camera
delivered, older ones are dropped), each retrieval bounded by
:data:`~handeye_cli.capture.cameras.GRAB_TIMEOUT_S`. Mono pixel formats arrive as grey
images, every other one converted to BGR. A Basler camera reports no intrinsics.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.cameras import (
    BACKENDS,
    GRAB_TIMEOUT_S,
    CameraInfo,
    DeviceCamera,
    DeviceCameraError,
    FeatureLimits,
    feature_error,
    feature_value,
    import_sdk,
)

BACKEND = BACKENDS["basler"]
EMULATION_CLASS = "BaslerCamEmu"
DEVICE_CLASSES = ("BaslerUsb", "BaslerGigE")


def _pylon() -> tuple[Any, Any]:
    """pypylon's ``pylon`` and ``genicam`` modules (MissingExtraError without the basler extra)."""
    pylon = import_sdk(BACKEND, "pypylon.pylon")
    genicam = import_sdk(BACKEND, "pypylon.genicam")
    return pylon, genicam


def device_classes() -> tuple[str, ...]:
    """The pylon device classes looked for: only the emulation's while ``PYLON_CAMEMU`` is set."""
    return (EMULATION_CLASS,) if os.environ.get("PYLON_CAMEMU", "").strip() else DEVICE_CLASSES


def _devices(pylon: Any, serial: str | None = None) -> list[Any]:
    """Device infos of the cameras found (always filtered by device class: no unfiltered discovery)."""
    filters = []
    for device_class in device_classes():
        info = pylon.DeviceInfo()
        info.SetDeviceClass(device_class)
        if serial:
            info.SetSerialNumber(serial)
        filters.append(info)
    return list(pylon.TlFactory.GetInstance().EnumerateDevices(filters))


def _reason(err: Exception) -> str:
    """The first sentence of a GenICam exception (without the file and line it was thrown at)."""
    text = " ".join(str(err).split())
    return text.split(" : ", 1)[0].rstrip(". ") or type(err).__name__


def list_cameras() -> list[CameraInfo]:
    """The Basler cameras pylon sees, with the largest image each offers."""
    pylon, genicam = _pylon()
    out = []
    for info in _devices(pylon):
        serial = info.GetSerialNumber()
        resolutions: tuple[str, ...] = ()
        note = "emulated (PYLON_CAMEMU)" if info.GetDeviceClass() == EMULATION_CLASS else ""
        try:
            camera = pylon.InstantCamera(pylon.TlFactory.GetInstance().CreateDevice(info))
            camera.Open()
            try:
                nodes = camera.GetNodeMap()
                resolutions = (f"up to {nodes.GetNode('Width').GetMax()}x{nodes.GetNode('Height').GetMax()}",)
            finally:
                camera.Close()
        except genicam.GenericException as err:
            note = f"cannot be opened now ({_reason(err)})"
        out.append(CameraInfo(f"basler:{serial}", f"{info.GetVendorName()} {info.GetModelName()}", serial,
                              resolutions, note))
    return out


def open_camera(target: str, options: list[tuple[str, str]]) -> BaslerCamera:
    """Open ``basler:TARGET`` (a serial, or empty for the first camera), set ``options``, start grabbing.

    Raises
    ------
    MissingExtraError
        pypylon is not installed.
    DeviceCameraError
        No camera with that serial, or it cannot be opened (in use by another program).
    UsageError
        An option names no feature of the camera, or a value it refuses.
    """
    pylon, genicam = _pylon()
    source = f"basler:{target}" if target else "basler"
    found = _devices(pylon, target or None)
    if not found:
        seen = ", ".join(d.GetSerialNumber() for d in _devices(pylon)) or "none"
        what = f"no Basler camera with serial {target}" if target else "no Basler camera found"
        raise DeviceCameraError(f"{what} (cameras found: {seen}): check the cable and the serial "
                                "(handeye cameras lists them)")
    info = found[0]
    try:
        camera = pylon.InstantCamera(pylon.TlFactory.GetInstance().CreateDevice(info))
        camera.Open()
    except genicam.GenericException as err:
        raise DeviceCameraError(f"cannot open Basler camera {info.GetSerialNumber()} ({_reason(err)}): "
                                "close the program using it (pylon Viewer, another capture) and retry") from err
    try:
        settings = {key: set_feature(camera.GetNodeMap(), source, key, value, genicam) for key, value in options}
        camera.StartGrabbing(pylon.GrabStrategy_LatestImageOnly)
    except BaseException:
        camera.Close()
        raise
    label = f"Basler {info.GetModelName()} (serial {info.GetSerialNumber()})"
    details = {"backend": "basler", "vendor": info.GetVendorName(), "model": info.GetModelName(),
               "serial": info.GetSerialNumber(), "settings": settings}
    return BaslerCamera(source, label, details, no_intrinsics_reason=f"{label} reports no intrinsics",
                        _camera=camera, _pylon=pylon)


def set_feature(nodes: Any, source: str, key: str, value: str, genicam: Any) -> Any:
    """Set the node ``key`` of ``nodes`` to ``value`` (text) after checking its type and range; the value read back.

    Raises
    ------
    UsageError
        No such feature, not writable, not a value of its type or outside its range.
    """
    node = nodes.GetNode(key)
    if node is None or not node.IsValid():
        raise feature_error(source, key, "the camera has no such feature (names are the camera's own, "
                                         "as pylon Viewer shows them: ExposureTime, Gain, Width...)")
    if not node.IsWritable():
        raise feature_error(source, key, "the camera does not let it be changed now")
    kind = PYLON_KINDS.get(type(node).__name__, "")
    numeric = kind in ("integer", "float")
    try:
        node.SetValue(feature_value(source, key, value, kind, FeatureLimits(
            low=node.GetMin() if numeric else 0.0, high=node.GetMax() if numeric else 0.0,
            unit=node.GetUnit() if numeric else "", entries=node.GetSymbolics() if kind == "enumeration" else ())))
        return node.GetValue()
    except genicam.GenericException as err:
        raise feature_error(source, key, f"the camera refused {value!r} ({_reason(err)})") from err


#: pypylon's parameter classes -> the kinds of feature :func:`~handeye_cli.capture.cameras.feature_value` sets
PYLON_KINDS = {"EnumParameter": "enumeration", "IntegerParameter": "integer", "FloatParameter": "float",
               "BooleanParameter": "boolean", "StringParameter": "string"}


class BaslerCamera(DeviceCamera):
    """An open, grabbing Basler camera (:func:`open_camera`)."""

    def __init__(self, source: str, label: str, info: dict[str, Any], no_intrinsics_reason: str,
                 _camera: Any, _pylon: Any) -> None:
        super().__init__(source, label, info, None, no_intrinsics_reason)
        self._camera = _camera
        self._pylon = _pylon
        self._converter: Any = None

    def grab(self) -> NDArray[np.uint8] | None:
        pylon = self._pylon
        result = self._camera.RetrieveResult(int(GRAB_TIMEOUT_S * 1000), pylon.TimeoutHandling_Return)
        if not result.IsValid():
            return None
        try:
            if not result.GrabSucceeded():
                return None
            if result.GetPixelType() == pylon.PixelType_Mono8:
                return np.array(result.GetArray(), dtype=np.uint8, copy=True)
            if self._converter is None:
                self._converter = pylon.ImageFormatConverter()
            mono = pylon.IsMono(result.GetPixelType())
            self._converter.OutputPixelFormat = pylon.PixelType_Mono8 if mono else pylon.PixelType_BGR8packed
            return np.array(self._converter.Convert(result).GetArray(), dtype=np.uint8, copy=True)
        finally:
            result.Release()

    def close(self) -> None:
        camera, self._camera = self._camera, None
        if camera is not None:
            try:
                camera.StopGrabbing()
            finally:
                camera.Close()
