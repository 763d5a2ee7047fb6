"""Loading vendor SDK libraries with ctypes and calling COM methods by vtable slot, for the device sources.

Windows SDKs (Kinect20.dll, Kinect10.dll) use the stdcall/COM calling convention:
``ctypes.WinDLL`` and ``WINFUNCTYPE``. Everywhere else (the test stand-ins, the
k4a libraries on Linux) the platform's C convention: ``CDLL`` and ``CFUNCTYPE``.
On 64-bit Windows the two conventions are the same, but 32-bit Python needs
the distinction.
"""

from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path
from typing import Sequence

from ...errors import DeviceError

IS_WINDOWS = sys.platform == "win32"

HRESULT = ctypes.c_int32
ULONG = ctypes.c_uint32  # 32-bit on Windows, also on Win64 (c_ulong is 64-bit on Linux)

# HRESULT values and what each means to a user of a depth sensor, with the fix. winerror.h for the
# general ones (Kinect SDK 2.0's Kinect.h defines no codes of its own: its calls return these);
# Kinect SDK 1.x NuiApi.h's _NUI_HRESULTS block ("ALSO DEFINED IN NuiError.h") for FACILITY_NUI 0x301,
# MAKE_HRESULT(SEVERITY_ERROR, FACILITY_NUI, n) = 0x83010000 + n. See docs/DEVICES.md.
_HRESULT_NAMES = {
    0x80004001: ("E_NOTIMPL", "the SDK does not implement this call: update the Kinect SDK"),
    0x80004003: ("E_POINTER", "a null pointer was passed (a bug in the binding): please report it"),
    0x80004004: ("E_ABORT", "the call was aborted: start the capture again"),
    0x80004005: ("E_FAIL", "unspecified failure: unplug the sensor, plug it in again and restart the capture"),
    0x8000000A: ("E_PENDING", "no new data yet"),
    0x8000FFFF: ("E_UNEXPECTED", "the SDK was in an unexpected state: close other Kinect programs and restart"),
    0x80010106: ("RPC_E_CHANGED_MODE", "COM was set up differently by another library in this process: run the "
                 "reader in its own process (the default)"),
    0x800401F0: ("CO_E_NOTINITIALIZED", "COM is not initialised in the reader (a bug): please report it"),
    0x80070005: ("E_ACCESSDENIED", "access denied: the sensor is in use by another program; close it"),
    0x80070006: ("E_HANDLE", "the sensor's handle is no longer valid: unplug and replug the sensor"),
    0x8007000E: ("E_OUTOFMEMORY", "out of memory: close other programs"),
    0x80070057: ("E_INVALIDARG", "invalid argument (a bug in the binding): please report it"),
    0x8007001F: ("ERROR_GEN_FAILURE", "the device is not functioning: replug it, or try another USB 3.0 port"),
    0x80070015: ("ERROR_NOT_READY / E_NUI_DEVICE_NOT_READY",
                 "the device is not ready: plug the power supply in and wait until its light is on"),
    0x800700AA: ("ERROR_BUSY", "the device is busy: the sensor is in use by another program; close it"),
    # Kinect SDK 1.x: FACILITY_NUI 0x301, and Win32-derived codes
    0x83010001: ("E_NUI_FRAME_NO_DATA", "no new frame yet"),
    0x83010002: ("E_NUI_STREAM_NOT_ENABLED", "the stream was not enabled (a bug in the binding): please report it"),
    0x83010003: ("E_NUI_IMAGE_STREAM_IN_USE", "another program uses the sensor's stream: close it"),
    0x83010004: ("E_NUI_FRAME_LIMIT_EXCEEDED", "too many frames held: restart the capture"),
    0x83010005: ("E_NUI_FEATURE_NOT_INITIALIZED", "skeleton tracking was not initialised: restart the capture"),
    0x83010006: ("E_NUI_NOTGENUINE", "not a genuine Kinect sensor: use a Microsoft Kinect"),
    0x83010007: ("E_NUI_INSUFFICIENTBANDWIDTH", "not enough USB bandwidth: use a USB port on another controller, "
                 "without a hub"),
    0x83010008: ("E_NUI_NOTSUPPORTED", "this Kinect model is not supported by the installed SDK: install SDK 1.8"),
    0x83010009: ("E_NUI_DEVICE_IN_USE", "the sensor is in use by another program: close it"),
    0x8301000D: ("E_NUI_DATABASE_NOT_FOUND", "the SDK's tracking database is missing: reinstall the Kinect SDK 1.8"),
    0x8301000E: ("E_NUI_DATABASE_VERSION_MISMATCH", "the SDK's tracking database is the wrong version: reinstall "
                 "the Kinect SDK 1.8"),
    0x8301000F: ("E_NUI_HARDWARE_FEATURE_UNAVAILABLE", "this sensor lacks the feature: a Kinect for Windows may be "
                 "needed"),
    0x83010014: ("E_NUI_NOTCONNECTED", "the sensor's hub is no longer connected: plug its USB cable in"),
    0x83010015: ("E_NUI_NOTREADY", "part of the sensor is not connected: check both the USB and the power cable"),
    0x830100AA: ("E_NUI_SKELETAL_ENGINE_BUSY", "skeleton tracking is in use by another program: close it"),
    0x8301027F: ("E_NUI_NOTPOWERED", "the hub and motor are connected but the camera is not powered: plug the "
                 "power supply in"),
    0x83010585: ("E_NUI_BADIINDEX", "no sensor at that index: check how many Kinects are plugged in"),
    0x80070103: ("E_NUI_NO_MORE_ITEMS", "no more sensors to list"),
    0x8007048F: ("E_NUI_DEVICE_NOT_CONNECTED", "no sensor is connected: plug the Kinect's USB and power in"),
    0x800704DF: ("E_NUI_ALREADY_INITIALIZED", "the sensor is already initialised by another program: close it"),
}

HRESULT_NAMES = {code: name for code, (name, _) in _HRESULT_NAMES.items()}
"""Code → name, for tests and docs."""

E_PENDING = 0x8000000A - (1 << 32)  # winerror.h E_PENDING as a signed 32-bit HRESULT


def hresult_text(hr: int) -> str:
    """``0x80004005 (E_FAIL: unspecified failure)`` for a (signed or unsigned) HRESULT."""
    code = hr & 0xFFFFFFFF
    name = _HRESULT_NAMES.get(code)
    return f"0x{code:08X}" + (f" ({name[0]}: {name[1]})" if name else "")


def failed(hr: int) -> bool:
    """True for a failure HRESULT (the sign bit set), like the SDK's FAILED() macro."""
    return hr < 0


def functype(restype, *argtypes):
    """A function-pointer type with the convention a COM/Win32 SDK uses on this platform."""
    maker = ctypes.WINFUNCTYPE if IS_WINDOWS else ctypes.CFUNCTYPE
    return maker(restype, *argtypes)


def load_library(
    explicit: str | None,
    *,
    env_var: str,
    default_names: Sequence[str],
    what: str,
    install_hint: str,
    stdcall: bool = False,
) -> tuple[ctypes.CDLL, str]:
    """Load a vendor library: ``explicit`` path, else ``$env_var``, else the first default name that loads.

    ``stdcall`` picks ``WinDLL`` on Windows. Returns ``(library, what_was_loaded)``;
    raises ``DeviceError`` naming every place tried and ``install_hint``.
    """
    loader = ctypes.WinDLL if (stdcall and IS_WINDOWS) else ctypes.CDLL
    candidates: list[str] = []
    if explicit:
        candidates = [explicit]
    elif os.environ.get(env_var):
        candidates = [os.environ[env_var]]
    else:
        candidates = list(default_names)
    errors = []
    for name in candidates:
        if (explicit or os.environ.get(env_var)) and not Path(name).exists():
            errors.append(f"{name}: no such file")
            continue
        try:
            return loader(name), name
        except OSError as e:
            text = str(e)
            errors.append(text if text.startswith(name) else f"{name}: {text}")
    tried = "; ".join(errors) if errors else "no candidate library names"
    raise DeviceError(f"cannot load {what} ({tried}). {install_hint} "
                      f"(or point {env_var} / --lib at the library)")


def bind(lib: ctypes.CDLL, name: str, restype, argtypes: Sequence, *, what: str):
    """``lib.name`` with its prototype set; a library without the symbol gets a clear DeviceError."""
    try:
        fn = getattr(lib, name)
    except AttributeError:
        raise DeviceError(f"{what} has no function {name}: wrong library or an unsupported SDK version") from None
    fn.restype = restype
    fn.argtypes = list(argtypes)
    return fn


class ComObject:
    """One COM interface pointer; methods are called by vtable slot with explicit prototypes.

    ``methods`` maps a method name to ``(slot, restype, argtypes)`` where argtypes
    exclude the leading ``This`` pointer. ``release()`` drops our reference once.
    """

    def __init__(self, pointer: int, interface: str, methods: dict[str, tuple[int, object, tuple]]):
        if not pointer:
            raise DeviceError(f"{interface}: the SDK returned a null interface pointer")
        self.pointer = ctypes.c_void_p(pointer)
        self.interface = interface
        self._methods = methods
        self._cache: dict[str, object] = {}
        self._vtable = ctypes.cast(self.pointer, ctypes.POINTER(ctypes.POINTER(ctypes.c_void_p)))[0]

    def _function(self, method: str):
        fn = self._cache.get(method)
        if fn is None:
            slot, restype, argtypes = self._methods[method]
            proto = functype(restype, ctypes.c_void_p, *argtypes)
            fn = proto(self._vtable[slot])
            self._cache[method] = fn
        return fn

    def call(self, method: str, *args) -> int:
        """Call ``method``; returns its result (an HRESULT for most)."""
        if not self.pointer:
            raise DeviceError(f"{self.interface}::{method} called after release (a bug in the binding)")
        return self._function(method)(self.pointer, *args)

    def check(self, method: str, *args, hint: str = "") -> int:
        """Call ``method`` and raise ``DeviceError`` on a failure HRESULT."""
        hr = self.call(method, *args)
        if failed(hr):
            raise DeviceError(f"{self.interface}::{method} failed with HRESULT {hresult_text(hr)}"
                              + (f". {hint}" if hint else ""))
        return hr

    def release(self) -> None:
        """Drop our reference (IUnknown::Release, slot 2); safe to call twice."""
        if self.pointer:
            try:
                self._function("Release")(self.pointer)
            finally:
                self.pointer = ctypes.c_void_p(None)
