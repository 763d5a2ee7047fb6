"""What each OSC skeleton sender puts on the wire, read from the sender's own source.

One ``SenderProfile`` per sender the ``osc`` source understands. Every fact here
(address, type tags, units, axes, confidence values, frame end) comes from the
file named in ``source``; docs/DEVICES.md has the table and the evidence, and
says which facts could not be checked against the sender's source.

All positions leave a profile in Kinect camera space, metres: right-handed, +Y
up, +Z from the sensor into the room, +X toward the sensor's own left (see
``core/coords.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ...core.skeleton import INFERRED, NOT_TRACKED, TRACKED

OSCELETON_NORMALISED_Z_MAX = 20.0
"""OSCeleton's default output puts z in 0..7.8 (``Z·7.8125/10000``); real-world millimetres
are hundreds or more. A first z below this means the normalised form."""


@dataclass(frozen=True)
class SenderProfile:
    key: str
    title: str
    address: str
    type_tags: str
    units: str
    axes: str
    confidence: str
    frame_end: str
    source: str
    setting: str
    port: int
    joint_set: str
    aliases: dict = field(default_factory=dict)
    """Sender joint words that name a different joint than their spelling says, per target joint set."""


# The Kinect SDK bridges name SDK joints with OpenNI words: "neck" is ShoulderCenter/SpineShoulder,
# "torso" is Spine/SpineMid and "waist" is HipCenter/SpineBase (TrackingInformation.cs, oscMapping).
_SDK_ALIASES = {
    "kinect_v2": {"neck": "spineshoulder", "torso": "spinemid", "waist": "spinebase"},
    "kinect_v1": {"neck": "shouldercenter", "torso": "spine", "waist": "hipcenter"},
    "openni_15": {"waist": "-"},
}

PROFILES: dict[str, SenderProfile] = {p.key: p for p in (
    SenderProfile(
        key="nimate", title="NI mate",
        address="/<Joint_Name>[_<user>] (or without the leading /), e.g. /Left_Shoulder, /Right_Hand_1",
        type_tags="fff (Basic) or fffffff (Basic + Orientation: x y z w qx qy qz)",
        units="metres", axes="NI mate's frame: Kinect camera space turned 180° about +Y, (x, y, z) → (−x, y, −z)",
        confidence="none on the wire: every joint sent is tracked", frame_end="/NI_mate_sync",
        source="Delicode/NI-mate-plugins: Blender/animation_delicode_ni_mate_tools.py (axes), "
               "Cinema4D/Delicode NI mate receiver 2.0/Delicode_NI_mate_receiver_2_0.pyp (metres, ×100 to cm)",
        setting="NI mate: Skeleton tracking → OSC format Basic (or Basic + Orientation); Preferences → Sync frames on",
        port=7000, joint_set="openni_15"),
    SenderProfile(
        key="osceleton", title="OSCeleton (OpenNI)",
        address="/joint, one OSC bundle per user per frame; /new_user i, /new_skel i, /lost_user i",
        type_tags="sifff (name, user, x, y, z); siffffd with -xb/-xg (…, confidence, time)",
        units="default: normalised x = (1280 − X)/2560, y = (960 − Y)/1920, z = Z·7.8125/10000 of OpenNI "
              "real-world millimetres (inverted exactly); with -xr/-xb raw real-world millimetres",
        axes="OpenNI real-world coordinates taken as Kinect camera space (handedness follows OSCeleton's "
             "mirror setting, -r; not checked against a running OSCeleton)",
        confidence="default: only joints with confidence ≥ 0.5 are sent (all tracked); "
                   "-xb/-xg: joints ≥ 0.1 with the NiTE confidence float",
        frame_end="the end of each user's bundle",
        source="Sensebloom/OSCeleton: src/OSCeleton.cpp (jointPos, genOscMsg); "
               "Zillode/OSCeleton-OpenNI: src/OSCeleton.cpp (-xr raw, genMidasMsg)",
        setting="OSCeleton -p <port> (default 7110); -xr for millimetres; not -q (Quartz Composer) or -k (Kitchen)",
        port=7110, joint_set="openni_15"),
    SenderProfile(
        key="osceleton_kinectsdk", title="OSCeleton-KinectSDK (Kinect SDK 1.8)",
        address="/joint, one message per datagram, in the order head … r_foot",
        type_tags="siiffffd (name, sensor, user, x, y, z, confidence, time)",
        units="millimetres (pointScale = 1000)", axes="Kinect SDK skeleton space with Y negated: (x, −y, z)",
        confidence="1.0 tracked, 0.5 inferred, 0.1 not tracked (JointToConfidenceValue)",
        frame_end="none: the last joint sent (r_foot), a repeated joint, or silence",
        source="Zillode/OSCeleton-KinectSDK: SkeletonBasics-WPF/TrackingInformation.cs, "
               "SkeletonBasics-WPF/MainWindow.xaml.cs (pointScale, port 7110)",
        setting="OSCeleton-KinectSDK oscPort <port> (default 7110), fullBody true",
        port=7110, joint_set="kinect_v1", aliases=_SDK_ALIASES),
    SenderProfile(
        key="osceleton_kinectsdk2", title="OSCeleton-KinectSDK2 (Kinect SDK 2.0)",
        address="/osceleton2/joint, one message per datagram, in the order head … r_foot",
        type_tags="siiffffd (name, sensor, user, x, y, z, confidence, time)",
        units="millimetres (pointScale = 1000; its README says centimetres, the code sends millimetres)",
        axes="Kinect camera space with Y negated: (x, −y, z)",
        confidence="1.0 tracked, 0.5 inferred, 0.1 not tracked (JointToConfidenceValue)",
        frame_end="none: the last joint sent (r_foot), a repeated joint, or silence",
        source="Zillode/OSCeleton-KinectSDK2: TrackingInformation.cs, OSCeleton.cs (pointScale, port 7110)",
        setting="OSCeleton-KinectSDK2 oscPort <port> (default 7110), fullBody true",
        port=7110, joint_set="kinect_v2", aliases=_SDK_ALIASES),
    SenderProfile(
        key="kinectv2osc", title="KinectV2-OSC (and forks)",
        address="/bodies/<TrackingId>/joints/<JointType>, then /bodies/<TrackingId>/hands/Left and …/Right",
        type_tags="fffs (x, y, z, Tracked|Inferred|NotTracked); older versions fff; hands ss (state, confidence)",
        units="metres", axes="Kinect camera space as the SDK gives it",
        confidence="the tracking state string", frame_end="/bodies/<id>/hands/Right ends each body",
        source="microcosm/KinectV2-OSC: Model/Network/MessageBuilder.cs, Model/Network/BodySender.cs, "
               "Properties/Resources.resx (PortNumber 12345, IpAddressFileName ip.txt)",
        setting="KinectV2-OSC: port 12345 by default, destination IPs in its ip.txt",
        port=12345, joint_set="kinect_v2"),
    SenderProfile(
        key="nuitrack", title="Nuitrack (nuitrack-osceleton)",
        address="/joint, one OSC bundle per skeleton per frame",
        type_tags="isfff (user, name, proj x, proj y, proj z)",
        units="projective: x and y 0..1 across the depth image, z real-world millimetres; converted with a "
              "pinhole of --proj-fov degrees",
        axes="image x to the right, y down, as the depth camera sees; (x, y, z) → camera "
             "((0.5 − x)·2·tan(h/2)·z, (0.5 − y)·2·tan(v/2)·z, z)",
        confidence="only joints with confidence ≥ 0.5 are sent (all tracked)",
        frame_end="the end of each skeleton's bundle",
        source="gogo2/nuitrack-osceleton: src/OSCSender.cpp, src/OSCSender.h; "
               "3DiVi/nuitrack-sdk: Nuitrack/include/nuitrack/types/Skeleton.h (proj)",
        setting="nuitrack-osceleton (default port 7110)",
        port=7110, joint_set="kinect_v2"),
)}

AUTO_JOINT_SET = "kinect_v2"
"""auto must announce its joint set before the first datagram: the Kinect v2 set holds every sender's joints."""


def confidence_state(value: float) -> int:
    """The tracking state a bridge's confidence float stands for (1.0, 0.5, 0.1 from JointToConfidenceValue)."""
    if not math.isfinite(value):
        return NOT_TRACKED
    if value >= 0.75:
        return TRACKED
    if value >= 0.3:
        return INFERRED
    return NOT_TRACKED


STATE_WORDS = {"tracked": TRACKED, "inferred": INFERRED, "nottracked": NOT_TRACKED}
"""KinectV2-OSC's ``TrackingState.ToString()`` words, lower-cased."""


def projective_to_camera(x: float, y: float, z_mm: float, fov_deg: tuple[float, float]) -> tuple[float, float, float]:
    """Nuitrack's normalised projective joint to Kinect camera space (m), for a pinhole of ``fov_deg`` (h, v).

    Image x grows to the camera's right, which is Kinect camera −X; image y grows downward.
    """
    th = math.tan(math.radians(fov_deg[0]) / 2.0)
    tv = math.tan(math.radians(fov_deg[1]) / 2.0)
    z = z_mm / 1000.0
    return ((0.5 - x) * 2.0 * th * z, (0.5 - y) * 2.0 * tv * z, z)


def camera_to_projective(p, fov_deg: tuple[float, float]) -> tuple[float, float, float]:
    """The inverse of ``projective_to_camera`` (what the sender computes from a real-world joint)."""
    th = math.tan(math.radians(fov_deg[0]) / 2.0)
    tv = math.tan(math.radians(fov_deg[1]) / 2.0)
    x, y, z = p
    return (0.5 - x / (2.0 * th * z), 0.5 - y / (2.0 * tv * z), z * 1000.0)


def osceleton_denormalise(x: float, y: float, z: float) -> tuple[float, float, float]:
    """OSCeleton's default 0..1 coordinates back to OpenNI real-world millimetres (jointPos, inverted)."""
    return (1280.0 - 2560.0 * x, 960.0 - 1920.0 * y, z * 10000.0 / 7.8125)
