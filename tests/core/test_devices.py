"""Device listing: known USB ids, what each sensor still needs, the CLI and the reader's --list-devices."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from kinect_retarget.reader import devices
from tests.conftest import REPO


class FakeUsbError(Exception):
    def __init__(self, errno):
        super().__init__(f"[Errno {errno}] Access denied (insufficient permissions)")
        self.errno = errno


class FakeDevice:
    """What list_devices reads from a pyusb device; ctrl_transfer answers like a Kinect v1 motor."""

    def __init__(self, vendor, product, bus=1, address=5, answer=None):
        self.idVendor, self.idProduct, self.bus, self.address = vendor, product, bus, address
        self.answer = bytes(10) if answer is None else answer
        self.transfers = []

    def ctrl_transfer(self, *args):
        self.transfers.append(args)
        if isinstance(self.answer, BaseException):
            raise self.answer
        return self.answer


def _scan(devs, tmp_path, platform="linux", libs=(), can_open=lambda node: True, rules=None, probe=True):
    root = tmp_path / "usb"
    for d in devs:
        node = root / f"{d.bus:03d}" / f"{d.address:03d}"
        node.parent.mkdir(parents=True, exist_ok=True)
        node.touch()
    rules_dir = tmp_path / "rules.d"
    rules_dir.mkdir(exist_ok=True)
    if rules:
        (rules_dir / "51-kinect.rules").write_text(rules)
    return devices.scan_devices(find=lambda: devs, platform=platform, udev_dirs=[rules_dir], dev_root=root,
                                library_present=lambda names, env=None: any(n in libs for n in names),
                                can_open=can_open, probe=probe)


def test_nothing_attached_says_so(tmp_path):
    scan = _scan([FakeDevice(0x8086, 0x1234)], tmp_path)  # an unrelated device is ignored
    assert scan.devices == []
    assert scan.text().startswith("No Kinect, Azure Kinect or Orbbec Femto sensor is attached")


def test_kinect_v1_on_linux_motor_ready_camera_needs_windows(tmp_path):
    motor = FakeDevice(0x045E, 0x02B0, address=6)
    scan = _scan([FakeDevice(0x045E, 0x02AE, address=5), motor, FakeDevice(0x045E, 0x02AD, address=7)], tmp_path)
    kinds = {d.kind: d for d in scan.devices}
    assert set(kinds) == {"kinect_v1_camera", "kinect_v1_motor", "kinect_v1_audio"}
    assert kinds["kinect_v1_motor"].ready and kinds["kinect_v1_motor"].source == "kinect1"
    assert motor.transfers == [(0xC0, 0x32, 0, 0, 10)]  # the harmless state read
    assert not kinds["kinect_v1_camera"].ready
    assert "Kinect for Windows SDK 1.8" in kinds["kinect_v1_camera"].missing[0]
    text = scan.text()
    assert "Kinect for Xbox 360 (motor, LED, accelerometer) [0x045e:0x02b0] (bus 1, address 6): ready" in text


def test_permission_problem_suggests_a_udev_rule_or_a_replug(tmp_path):
    denied = lambda node: False  # noqa: E731 - tests run as root, where os.access always agrees
    scan = _scan([FakeDevice(0x045E, 0x02B0)], tmp_path, can_open=denied)
    (motor,) = scan.devices
    assert not motor.ready
    assert 'ATTR{idVendor}=="045e"' in motor.missing[0] and "udev rule" in motor.missing[0]
    scan = _scan([FakeDevice(0x045E, 0x02B0)], tmp_path, can_open=denied,
                 rules='SUBSYSTEM=="usb", ATTR{idVendor}=="045e", MODE="0666"\n')
    assert "udevadm trigger" in scan.devices[0].missing[0]


@pytest.mark.parametrize("answer, words", [
    (FakeUsbError(13), "no permission to use the motor"),
    (NotImplementedError(), "Zadig"),
    (bytes(4), "4 bytes instead of 10"),
])
def test_motor_probe_failures_say_what_to_do(tmp_path, answer, words):
    (motor,) = _scan([FakeDevice(0x045E, 0x02B0, answer=answer)], tmp_path).devices
    assert not motor.ready and words in motor.missing[0]


def test_kinect_v2_needs_windows_and_the_sdk(tmp_path):
    (v2,) = _scan([FakeDevice(0x045E, 0x02C4)], tmp_path, platform="linux").devices
    assert not v2.ready and "Windows" in v2.missing[0]
    (v2,) = _scan([FakeDevice(0x045E, 0x02D8)], tmp_path, platform="win32").devices
    assert v2.missing == ["install the Kinect for Windows SDK 2.0 (Kinect20.dll); a USB 3.0 port is required"]
    (v2,) = _scan([FakeDevice(0x045E, 0x02C4)], tmp_path, platform="win32", libs=("Kinect20",)).devices
    assert v2.ready and v2.source == "kinect2"


def test_azure_and_femto_need_k4a_and_k4abt(tmp_path):
    scan = _scan([FakeDevice(0x045E, 0x097C), FakeDevice(0x2BC5, 0x066B, address=9)], tmp_path)
    azure_kinect, femto = scan.devices
    assert azure_kinect.kind == "azure_kinect" and len(azure_kinect.missing) == 2
    assert femto.kind == "orbbec_femto" and "OrbbecSDK K4A Wrapper" in femto.missing[0]
    assert "0x066b" in femto.name
    scan = _scan([FakeDevice(0x045E, 0x097C)], tmp_path, libs=("k4a", "k4abt"))
    assert scan.devices[0].ready and scan.devices[0].source == "azure"


def test_json_shape(tmp_path):
    d = _scan([FakeDevice(0x045E, 0x02B0)], tmp_path).as_dict()
    assert json.loads(json.dumps(d))["devices"][0]["product_id"] == "0x02b0"


def test_without_pyusb_the_scan_says_why(monkeypatch):
    monkeypatch.setitem(sys.modules, "usb", None)
    monkeypatch.setitem(sys.modules, "usb.core", None)
    scan = devices.scan_devices()
    assert scan.devices == [] and "pyusb is not installed" in scan.usb_problem
    assert scan.text().startswith("Cannot list USB devices: pyusb is not installed")


def test_cli_and_reader_on_this_machine_say_none_is_attached():
    cli = subprocess.run([sys.executable, "-m", "kinect_retarget", "devices"], cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert cli.returncode == 0, cli.stderr
    assert cli.stdout.startswith(("No Kinect, Azure Kinect or Orbbec Femto sensor is attached",
                                  "Cannot list USB devices")), cli.stdout
    as_json = subprocess.run([sys.executable, "-m", "kinect_retarget", "devices", "--json"], cwd=REPO,
                             capture_output=True, text=True, timeout=60)
    assert as_json.returncode == 0 and "devices" in json.loads(as_json.stdout)
    reader = subprocess.run([sys.executable, "-m", "kinect_retarget.reader", "--list-devices"], cwd=REPO,
                            capture_output=True, text=True, timeout=60)
    assert reader.returncode == 0, reader.stderr
    assert isinstance(json.loads(reader.stdout)["devices"], list)
