"""Encoders that turn a take into the exact datagrams each OSC sender emits, written from the
sender's own source (not from our decoder): addresses, type tags, units, axes, confidence values
and frame markers. The repository and file behind each one are named in its docstring and in
docs/DEVICES.md.

A take here is Kinect v2 camera space (metres, +Y up, +X the sensor's left), as the Kinect SDK
gives joints to the bridges. Each encoder returns one list of datagrams per frame, and a table
``{sent joint name: Kinect v2 joint it carries}``.
"""

from __future__ import annotations

import math

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from kinect_retarget.core.skeleton import INFERRED, KINECT_V2, TRACKED

V2 = {name: i for i, name in enumerate(KINECT_V2.joints)}
EPOCH_MS = 1.7e12


def message(address: str, *typed) -> bytes:
    """One OSC message; ``typed`` is (value, tag) pairs so the tags are exactly the sender's."""
    b = OscMessageBuilder(address)
    for value, tag in typed:
        b.add_arg(value, tag)
    return b.build().dgram


def bundle(messages: list[bytes]) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    for m in messages:
        b.add_content(OscMessage(m))
    return b.build().dgram


def _xyz(body, joint: str):
    p = body.positions[V2[joint]]
    return (0.0, 0.0, 0.0) if not np.isfinite(p).all() else tuple(float(c) for c in p)


def _state(body, joint: str) -> int:
    return int(body.states[V2[joint]])


# ---------------------------------------------------------------- OSCeleton-KinectSDK / SDK2

# TrackingInformation.cs oscMapping with the JointType each fullBody call passes (indices 5, 10, 11, 16 unused).
SDK2_JOINTS = [("head", "Head"), ("neck", "SpineShoulder"), ("torso", "SpineMid"), ("waist", "SpineBase"),
               ("l_shoulder", "ShoulderLeft"), ("l_elbow", "ElbowLeft"), ("l_wrist", "WristLeft"),
               ("l_hand", "HandLeft"), ("r_shoulder", "ShoulderRight"), ("r_elbow", "ElbowRight"),
               ("r_wrist", "WristRight"), ("r_hand", "HandRight"), ("l_hip", "HipLeft"), ("l_knee", "KneeLeft"),
               ("l_ankle", "AnkleLeft"), ("l_foot", "FootLeft"), ("r_hip", "HipRight"), ("r_knee", "KneeRight"),
               ("r_ankle", "AnkleRight"), ("r_foot", "FootRight")]
POINT_SCALE = 1000  # OSCeleton.cs / MainWindow.xaml.cs: private const int pointScale = 1000


def sdk_confidence(state: int) -> float:
    """JointToConfidenceValue: Tracked 1, Inferred 0.5, NotTracked 0.1."""
    return 1.0 if state == TRACKED else 0.5 if state == INFERRED else 0.1


def encode_kinectsdk(frames, *, address: str = "/osceleton2/joint", sensor: int = 0):
    """Zillode/OSCeleton-KinectSDK2 TrackingInformation.cs SendJointMessage (and, with ``address="/joint"``,
    Zillode/OSCeleton-KinectSDK SkeletonBasics-WPF/TrackingInformation.cs: the SDK 1.8 joints HipCenter,
    Spine, ShoulderCenter carry the same values as SpineBase, SpineMid, SpineShoulder here): one message
    per datagram, ``siiffffd`` = name, sensor, user, x·1000, −y·1000, z·1000, confidence, time."""
    out = []
    for k, frame in enumerate(frames):
        datagrams = []
        for user, body in enumerate(frame.bodies, start=1):
            for name, joint in SDK2_JOINTS:
                x, y, z = _xyz(body, joint)
                datagrams.append(message(address, (name, "s"), (sensor, "i"), (user, "i"),
                                         (x * POINT_SCALE, "f"), (-y * POINT_SCALE, "f"), (z * POINT_SCALE, "f"),
                                         (sdk_confidence(_state(body, joint)), "f"), (EPOCH_MS + 33.3 * k, "d")))
        out.append(datagrams)
    return out, dict(SDK2_JOINTS)


# ---------------------------------------------------------------- KinectV2-OSC

STATE_STRINGS = {TRACKED: "Tracked", INFERRED: "Inferred", 0: "NotTracked"}
TRACKING_ID_BASE = 72057594037928960  # Kinect v2 TrackingIds are 64-bit numbers of this size


def encode_kinectv2osc(frames, *, with_state: bool = True):
    """microcosm/KinectV2-OSC Model/Network/BodySender.cs + MessageBuilder.cs: for each tracked body, every
    joint of body.Joints (JointType order) as ``/bodies/{TrackingId}/joints/{JointType}`` x y z (metres,
    as the SDK gives them) and the state string, then ``/hands/Left`` and ``/hands/Right`` (state, confidence).
    ``with_state=False`` is the older MessageBuilder.cs (x y z only, no hands)."""
    out = []
    for frame in frames:
        datagrams = []
        for i, body in enumerate(frame.bodies):
            tid = TRACKING_ID_BASE + 11 * (i + 1)
            for joint in KINECT_V2.joints:
                x, y, z = _xyz(body, joint)
                args = [(x, "f"), (y, "f"), (z, "f")]
                if with_state:
                    args.append((STATE_STRINGS[_state(body, joint)], "s"))
                datagrams.append(message(f"/bodies/{tid}/joints/{joint}", *args))
            if with_state:
                datagrams.append(message(f"/bodies/{tid}/hands/Left", ("Open", "s"), ("High", "s")))
                datagrams.append(message(f"/bodies/{tid}/hands/Right", ("Closed", "s"), ("Low", "s")))
        out.append(datagrams)
    return out, {j: j for j in KINECT_V2.joints}


# ---------------------------------------------------------------- NI mate

NIMATE_JOINTS = [("Head", "Head"), ("Neck", "Neck"), ("Torso", "SpineMid"), ("Left_Shoulder", "ShoulderLeft"),
                 ("Left_Elbow", "ElbowLeft"), ("Left_Hand", "HandLeft"), ("Right_Shoulder", "ShoulderRight"),
                 ("Right_Elbow", "ElbowRight"), ("Right_Hand", "HandRight"), ("Left_Hip", "HipLeft"),
                 ("Left_Knee", "KneeLeft"), ("Left_Foot", "FootLeft"), ("Right_Hip", "HipRight"),
                 ("Right_Knee", "KneeRight"), ("Right_Foot", "FootRight")]


def encode_nimate(frames):
    """NI mate "Basic": ``/<Joint_Name>`` x y z in metres in NI mate's frame, then ``/NI_mate_sync``.
    NI mate itself is closed; the frame is the one Delicode's Blender add-on reads
    (Delicode/NI-mate-plugins Blender/animation_delicode_ni_mate_tools.py: Blender = (x, −z, y)), which after
    our camera → world turn is camera (−x, y, −z); metres from the Cinema 4D plugin's ×100 into centimetres.
    Joints the tracker lost are not sent."""
    out = []
    for frame in frames:
        datagrams = []
        for user, body in enumerate(frame.bodies):
            suffix = "" if user == 0 else f"_{user}"
            for name, joint in NIMATE_JOINTS:
                if _state(body, joint) == 0:
                    continue
                x, y, z = _xyz(body, joint)
                datagrams.append(message(f"/{name}{suffix}", (-x, "f"), (y, "f"), (-z, "f")))
        datagrams.append(message("/NI_mate_sync", (1.0, "f")))
        out.append(datagrams)
    return out, dict(NIMATE_JOINTS)


# ---------------------------------------------------------------- OSCeleton (OpenNI)

# Sensebloom/OSCeleton src/OSCeleton.cpp sendOSC order, the joints NiTE tracks (collars, wrists, fingertips,
# waist and ankles are "not working yet" in its README and are left out here).
OSCELETON_JOINTS = [("head", "Head"), ("neck", "Neck"), ("l_shoulder", "ShoulderLeft"), ("l_elbow", "ElbowLeft"),
                    ("l_hand", "HandLeft"), ("r_shoulder", "ShoulderRight"), ("r_elbow", "ElbowRight"),
                    ("r_hand", "HandRight"), ("torso", "SpineMid"), ("l_hip", "HipLeft"), ("l_knee", "KneeLeft"),
                    ("l_foot", "FootLeft"), ("r_hip", "HipRight"), ("r_knee", "KneeRight"), ("r_foot", "FootRight")]


def nite_confidence(state: int) -> float:
    return 1.0 if state == TRACKED else 0.5 if state == INFERRED else 0.0


def encode_osceleton(frames, *, mode: str = "normalised"):
    """OSCeleton's ``/joint``, one bundle per user per frame. ``normalised`` (the default output,
    Sensebloom/OSCeleton src/OSCeleton.cpp jointPos + genOscMsg): ``sifff`` with x = (1280 − X)/2560,
    y = (960 − Y)/1920, z = Z·7.8125/10000 of real-world millimetres, joints with confidence ≥ 0.5 only.
    ``mm`` (-xr, Zillode/OSCeleton-OpenNI): the same in raw millimetres. ``midas`` (-xb,
    Zillode/OSCeleton-OpenNI genMidasMsg): ``siffffd``, joints with confidence ≥ 0.1, then confidence and time."""
    out = []
    for k, frame in enumerate(frames):
        datagrams = []
        for user, body in enumerate(frame.bodies, start=1):
            msgs = []
            for name, joint in OSCELETON_JOINTS:
                conf = nite_confidence(_state(body, joint))
                if conf < (0.1 if mode == "midas" else 0.5):
                    continue
                x, y, z = (c * 1000.0 for c in _xyz(body, joint))
                if mode == "normalised":
                    x, y, z = (1280 - x) / 2560, (960 - y) / 1920, z * 7.8125 / 10000
                args = [(name, "s"), (user, "i"), (x, "f"), (y, "f"), (z, "f")]
                if mode == "midas":
                    args += [(conf, "f"), (EPOCH_MS + 33.3 * k, "d")]
                msgs.append(message("/joint", *args))
            datagrams.append(bundle(msgs))
        out.append(datagrams)
    return out, dict(OSCELETON_JOINTS)


# ---------------------------------------------------------------- Nuitrack (nuitrack-osceleton)

NUITRACK_JOINTS = [("head", "Head"), ("neck", "Neck"), ("torso", "SpineMid"), ("waist", "SpineBase"),
                   ("l_collar", "SpineShoulder"), ("l_shoulder", "ShoulderLeft"), ("l_elbow", "ElbowLeft"),
                   ("l_wrist", "WristLeft"), ("l_hand", "HandLeft"), ("r_collar", "SpineShoulder"),
                   ("r_shoulder", "ShoulderRight"), ("r_elbow", "ElbowRight"), ("r_wrist", "WristRight"),
                   ("r_hand", "HandRight"), ("l_hip", "HipLeft"), ("l_knee", "KneeLeft"), ("l_ankle", "AnkleLeft"),
                   ("r_hip", "HipRight"), ("r_knee", "KneeRight"), ("r_ankle", "AnkleRight")]
"""JointType order (3DiVi nuitrack-sdk Skeleton.h) with the names of nuitrack-osceleton OSCSender.h; the
fingertips and feet are "not used in the current version" and never sent. The collars have no Kinect v2
joint: they arrive as unknown joints."""


def encode_nuitrack(frames, *, fov=(60.0, 49.5)):
    """gogo2/nuitrack-osceleton src/OSCSender.cpp processSkeleton: one bundle per skeleton, ``/joint``
    ``isfff`` = id, name, proj.x, proj.y, proj.z for joints with confidence ≥ 0.5; proj is 0..1 across the
    depth image, z real millimetres (3DiVi/nuitrack-sdk Skeleton.h). The image is the camera's view: x to
    its right (Kinect camera −X), y down; here a pinhole of ``fov`` degrees."""
    th, tv = (math.tan(math.radians(a) / 2.0) for a in fov)
    out = []
    for frame in frames:
        datagrams = []
        for user, body in enumerate(frame.bodies, start=1):
            msgs = []
            for name, joint in NUITRACK_JOINTS:
                if _state(body, joint) != TRACKED:  # inferred joints come with low confidence: not sent
                    continue
                x, y, z = _xyz(body, joint)
                msgs.append(message("/joint", (user, "i"), (name, "s"), (0.5 - x / (2 * th * z), "f"),
                                    (0.5 - y / (2 * tv * z), "f"), (z * 1000.0, "f")))
            datagrams.append(bundle(msgs))
        out.append(datagrams)
    return out, {n: j for n, j in NUITRACK_JOINTS if "collar" not in n}


SENDERS = {
    "nimate": lambda frames: encode_nimate(frames),
    "osceleton": lambda frames: encode_osceleton(frames, mode="normalised"),
    "osceleton_mm": lambda frames: encode_osceleton(frames, mode="mm"),
    "osceleton_midas": lambda frames: encode_osceleton(frames, mode="midas"),
    "osceleton_kinectsdk": lambda frames: encode_kinectsdk(frames, address="/joint"),
    "osceleton_kinectsdk2": lambda frames: encode_kinectsdk(frames),
    "kinectv2osc": lambda frames: encode_kinectv2osc(frames),
    "kinectv2osc_old": lambda frames: encode_kinectv2osc(frames, with_state=False),
    "nuitrack": lambda frames: encode_nuitrack(frames),
}
"""Fixture name → encoder; the profile each one must be read with is ``PROFILE_OF``."""

PROFILE_OF = {"osceleton_mm": "osceleton", "osceleton_midas": "osceleton", "kinectv2osc_old": "kinectv2osc"}
CARRIES_STATES = {"osceleton_kinectsdk", "osceleton_kinectsdk2", "kinectv2osc", "osceleton_midas"}
"""Fixtures whose sender puts each joint's tracking state on the wire (the others drop what is not tracked)."""
