"""Which depth sensors are plugged in (a pyusb scan) and, for each, what is still missing to use it.

Known USB ids: Microsoft (0x045E) Kinect for Xbox 360 camera 0x02AE, motor 0x02B0,
audio 0x02AD; Kinect for Windows v1 0x02BF; Kinect v2 0x02C4 / 0x02D8; Azure
Kinect depth camera 0x097C; Orbbec (0x2BC5) Femto cameras (any product id).
libusb comes from the ``libusb-package`` wheel when it is installed (Windows and
macOS need it), else pyusb's default backend. Nothing here opens a camera; the
Kinect v1 motor may be probed with a harmless state read (``probe=True``).
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

MICROSOFT, ORBBEC = 0x045E, 0x2BC5

# (vendor, product) -> (kind, name, the reader source that uses it)
KNOWN: dict[tuple[int, int], tuple[str, str, str | None]] = {
    (MICROSOFT, 0x02AE): ("kinect_v1_camera", "Kinect for Xbox 360 (camera)", "kinect1"),
    (MICROSOFT, 0x02B0): ("kinect_v1_motor", "Kinect for Xbox 360 (motor, LED, accelerometer)", "kinect1"),
    (MICROSOFT, 0x02AD): ("kinect_v1_audio", "Kinect for Xbox 360 (audio)", None),
    (MICROSOFT, 0x02BF): ("kinect_v1_windows", "Kinect for Windows v1 (camera)", "kinect1"),
    (MICROSOFT, 0x02C4): ("kinect_v2", "Kinect v2 / Kinect for Windows v2", "kinect2"),
    (MICROSOFT, 0x02D8): ("kinect_v2", "Kinect v2 (Xbox One Kinect with adapter)", "kinect2"),
    (MICROSOFT, 0x097C): ("azure_kinect", "Azure Kinect DK (depth camera)", "azure"),
}

UDEV_DIRS = (Path("/etc/udev/rules.d"), Path("/lib/udev/rules.d"), Path("/usr/lib/udev/rules.d"))
DEV_USB = Path("/dev/bus/usb")


@dataclass
class DeviceInfo:
    """One plugged-in sensor (or sensor part) and what it needs; ``ready`` when nothing is missing."""

    kind: str
    name: str
    vendor_id: str  # "0x045e"
    product_id: str
    bus: int | None
    address: int | None
    source: str | None  # the reader's --source for it
    ready: bool
    missing: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class DeviceScan:
    """The result of one USB scan: the devices found, or why the scan could not run."""

    devices: list[DeviceInfo]
    usb_problem: str | None = None
    backend: str | None = None

    def as_dict(self) -> dict:
        return {"devices": [d.as_dict() for d in self.devices], "usb_problem": self.usb_problem,
                "backend": self.backend}

    def text(self) -> str:
        return format_devices(self.devices, usb_problem=self.usb_problem)


# ------------------------------------------------------------------ USB access


def _usb_backend():
    """``(backend or None, description, problem or None)``: libusb-package's libusb first, then pyusb's default."""
    try:
        import usb.core  # noqa: F401  (pyusb)
    except ImportError:
        return None, None, ("pyusb is not installed, so USB devices cannot be listed; reinstall the add-on "
                            "(its wheels carry pyusb) or `pip install pyusb libusb-package`")
    try:
        import libusb_package

        backend = libusb_package.get_libusb1_backend()
        if backend is not None:
            return backend, "libusb from the libusb-package wheel", None
    except Exception:  # a broken wheel: fall back to the system libusb
        pass
    import usb.backend.libusb1

    backend = usb.backend.libusb1.get_backend()
    if backend is not None:
        return backend, "the system libusb-1.0", None
    return None, None, ("no USB backend: pyusb found no libusb-1.0 library. On Windows and macOS install the "
                        "`libusb-package` wheel; on Linux install libusb-1.0 (e.g. `sudo apt install libusb-1.0-0`)")


def _find_all(backend) -> list:
    import usb.core

    return list(usb.core.find(find_all=True, backend=backend))


# ------------------------------------------------------------------ what is missing


def _library_present(names: Iterable[str], env_var: str | None = None) -> bool:
    if env_var and os.environ.get(env_var):
        return Path(os.environ[env_var]).exists()
    for name in names:
        if ctypes.util.find_library(name):
            return True
        if sys.platform == "win32":
            system32 = Path(os.environ.get("SystemRoot", r"C:\Windows")) / "System32" / f"{name}.dll"
            if system32.exists():
                return True
    return False


def _udev_rule_mentions(vendor_hex: str, udev_dirs: Iterable[Path]) -> Path | None:
    for folder in udev_dirs:
        try:
            rules = sorted(folder.glob("*.rules"))
        except OSError:
            continue
        for rule in rules:
            try:
                if vendor_hex in rule.read_text(errors="replace").lower():
                    return rule
            except OSError:
                continue
    return None


def _can_open(node: Path) -> bool:
    return os.access(node, os.R_OK | os.W_OK)


def _permission_problem(dev, vendor: int, udev_dirs: Iterable[Path], dev_root: Path,
                        can_open: Callable[[Path], bool]) -> str | None:
    """On Linux: whether this user may open the device node, and what to do if not."""
    bus, address = getattr(dev, "bus", None), getattr(dev, "address", None)
    if bus is None or address is None:
        return None
    node = dev_root / f"{bus:03d}" / f"{address:03d}"
    if not node.exists() or can_open(node):
        return None
    vendor_hex = f"{vendor:04x}"
    rule = _udev_rule_mentions(vendor_hex, udev_dirs)
    if rule is not None:
        return (f"no permission to open {node}, although {rule} mentions vendor {vendor_hex}: unplug and replug "
                f"the sensor, or run `sudo udevadm control --reload-rules && sudo udevadm trigger`")
    return (f"no permission to open {node}: add a udev rule, e.g. /etc/udev/rules.d/51-kinect-retarget.rules with "
            f'SUBSYSTEM=="usb", ATTR{{idVendor}}=="{vendor_hex}", MODE="0666" (see docs/DEVICES.md), then replug')


def _probe_motor(dev) -> str | None:
    """A harmless state read from a Kinect v1 motor: None when it answers, else what to do."""
    try:
        data = dev.ctrl_transfer(0xC0, 0x32, 0, 0, 10)
    except NotImplementedError:
        return ("pyusb cannot talk to the motor with the current driver: on Windows install the WinUSB driver for "
                "'Xbox NUI Motor' with Zadig (this replaces the Kinect SDK 1.8 driver for the motor only)")
    except Exception as e:  # usb.core.USBError and friends: access and driver problems
        errno = getattr(e, "errno", None)
        if errno == 13:
            return "no permission to use the motor: add the udev rule from docs/DEVICES.md and replug"
        return f"the motor did not answer a state read ({e}); check the driver (Zadig: WinUSB on Windows)"
    if len(data) != 10:
        return f"the motor answered a state read with {len(data)} bytes instead of 10; is it a Kinect for Xbox 360?"
    return None


def _needs(kind: str, platform: str, library_present: Callable[..., bool]) -> list[str]:
    """SDK requirements of a sensor kind on this platform, as instructions."""
    windows = platform == "win32"
    if kind in ("kinect_v1_camera", "kinect_v1_windows"):
        if not windows:
            return ["skeleton tracking for the Kinect v1 needs the Kinect for Windows SDK 1.8, which runs on Windows "
                    "only (motor, LED and accelerometer work here through pyusb)"]
        if not library_present(("Kinect10",), "KINECT_RETARGET_KINECT10_LIB"):
            return ["install the Kinect for Windows SDK 1.8 (Kinect10.dll) for skeleton tracking"]
        return []
    if kind == "kinect_v2":
        if not windows:
            return ["Kinect v2 body tracking needs the Kinect for Windows SDK 2.0, which runs on Windows 8/10/11 only; "
                    "record on a Windows machine and bridge it over TCP (--serve / --source tcp)"]
        if not library_present(("Kinect20",), "KINECT_RETARGET_KINECT20_LIB"):
            return ["install the Kinect for Windows SDK 2.0 (Kinect20.dll); a USB 3.0 port is required"]
        return []
    if kind in ("azure_kinect", "orbbec_femto"):
        out = []
        sdk = "the OrbbecSDK K4A Wrapper (k4a library for Femto cameras)" if kind == "orbbec_femto" \
            else "the Azure Kinect Sensor SDK 1.4 (k4a)"
        if not library_present(("k4a",), "KINECT_RETARGET_K4A_LIB"):
            out.append(f"install {sdk}, or point KINECT_RETARGET_K4A_LIB at its k4a library")
        if not library_present(("k4abt",), "KINECT_RETARGET_K4ABT_LIB"):
            out.append("install the Azure Kinect Body Tracking SDK 1.1 (k4abt) with its GPU runtime, or point "
                       "KINECT_RETARGET_K4ABT_LIB at it")
        return out
    return []


# ------------------------------------------------------------------ public


def scan_devices(
    *,
    find: Callable[[], list] | None = None,
    platform: str | None = None,
    udev_dirs: Iterable[Path] = UDEV_DIRS,
    dev_root: Path = DEV_USB,
    library_present: Callable[..., bool] = _library_present,
    can_open: Callable[[Path], bool] = _can_open,
    probe: bool = True,
) -> DeviceScan:
    """Scan USB for known sensors; never raises for a missing backend (``usb_problem`` says it).

    ``find`` (tests) returns pyusb-like devices with ``idVendor``, ``idProduct``,
    ``bus``, ``address`` and ``ctrl_transfer``; ``platform`` overrides ``sys.platform``;
    ``library_present(names, env_var)`` and ``can_open(device_node)`` replace the
    SDK and permission checks.
    """
    platform = platform or sys.platform
    udev_dirs = tuple(udev_dirs)
    backend_name = "injected"
    if find is None:
        backend, backend_name, problem = _usb_backend()
        if backend is None:
            return DeviceScan([], usb_problem=problem)
        try:
            raw = _find_all(backend)
        except Exception as e:  # libusb could not enumerate (no bus, sandbox)
            return DeviceScan([], usb_problem=f"the USB scan failed: {e}", backend=backend_name)
    else:
        raw = list(find())
    found = []
    for dev in raw:
        vendor, product = int(dev.idVendor), int(dev.idProduct)
        known = KNOWN.get((vendor, product))
        if known is None and vendor == ORBBEC:
            known = ("orbbec_femto", f"Orbbec camera (product 0x{product:04x}; Femto Bolt/Mega use k4a)", "azure")
        if known is None:
            continue
        kind, name, source = known
        missing = list(_needs(kind, platform, library_present))
        if platform.startswith("linux"):
            problem = _permission_problem(dev, vendor, udev_dirs, dev_root, can_open)
            if problem:
                missing.append(problem)
        if kind == "kinect_v1_motor" and probe and not missing:
            problem = _probe_motor(dev)
            if problem:
                missing.append(problem)
        found.append(DeviceInfo(kind=kind, name=name, vendor_id=f"0x{vendor:04x}", product_id=f"0x{product:04x}",
                                bus=getattr(dev, "bus", None), address=getattr(dev, "address", None),
                                source=source, ready=not missing, missing=missing))
    return DeviceScan(found, backend=backend_name)


def list_devices(**kwargs) -> list[DeviceInfo]:
    """The known sensors plugged in now (``scan_devices(**kwargs).devices``); [] when USB cannot be scanned."""
    return scan_devices(**kwargs).devices


def format_devices(devices: list[DeviceInfo], *, usb_problem: str | None = None) -> str:
    """Human-readable lines for ``devices`` (what ``python -m kinect_retarget devices`` prints)."""
    if usb_problem:
        return f"Cannot list USB devices: {usb_problem}"
    if not devices:
        return ("No Kinect, Azure Kinect or Orbbec Femto sensor is attached (USB scan found none). Recorded takes "
                "still work: --source replay, or --source tcp from a machine with a sensor.")
    lines = []
    for d in devices:
        where = f" (bus {d.bus}, address {d.address})" if d.bus is not None else ""
        state = "ready" if d.ready else "not ready"
        use = f", --source {d.source}" if d.source else ""
        lines.append(f"{d.name} [{d.vendor_id}:{d.product_id}]{where}: {state}{use}")
        lines.extend(f"  - {m}" for m in d.missing)
    return "\n".join(lines)
