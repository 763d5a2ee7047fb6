"""The error table: every Kinect SDK 1.8 FACILITY_NUI code and the SDK 2.0 / winerror.h codes a user can meet
get their name and a one-line fix (values recomputed here from the headers' definitions)."""

from __future__ import annotations

import pytest

from kinect_retarget.reader.sources._native import HRESULT_NAMES, hresult_text


def make_hresult_nui(code: int) -> int:
    """NuiApi.h / NuiError.h: MAKE_HRESULT(SEVERITY_ERROR, FACILITY_NUI = 0x301, code)."""
    return (1 << 31) | (0x301 << 16) | code


def hresult_from_win32(err: int) -> int:
    return 0x80070000 | err


NUI = [("E_NUI_FRAME_NO_DATA", 1), ("E_NUI_STREAM_NOT_ENABLED", 2), ("E_NUI_IMAGE_STREAM_IN_USE", 3),
       ("E_NUI_FRAME_LIMIT_EXCEEDED", 4), ("E_NUI_FEATURE_NOT_INITIALIZED", 5), ("E_NUI_NOTGENUINE", 6),
       ("E_NUI_INSUFFICIENTBANDWIDTH", 7), ("E_NUI_NOTSUPPORTED", 8), ("E_NUI_DEVICE_IN_USE", 9),
       ("E_NUI_DATABASE_NOT_FOUND", 13), ("E_NUI_DATABASE_VERSION_MISMATCH", 14),
       ("E_NUI_HARDWARE_FEATURE_UNAVAILABLE", 15), ("E_NUI_NOTCONNECTED", 20),  # ERROR_BAD_UNIT
       ("E_NUI_NOTREADY", 21),  # ERROR_NOT_READY
       ("E_NUI_SKELETAL_ENGINE_BUSY", 170),  # ERROR_BUSY
       ("E_NUI_NOTPOWERED", 639),  # ERROR_INSUFFICIENT_POWER
       ("E_NUI_BADIINDEX", 1413)]  # ERROR_INVALID_INDEX
WIN32 = [("E_NUI_DEVICE_NOT_CONNECTED", 1167), ("E_NUI_DEVICE_NOT_READY", 21), ("E_NUI_ALREADY_INITIALIZED", 1247),
         ("E_NUI_NO_MORE_ITEMS", 259), ("E_ACCESSDENIED", 5), ("E_HANDLE", 6), ("E_OUTOFMEMORY", 14),
         ("E_INVALIDARG", 87), ("ERROR_GEN_FAILURE", 31), ("ERROR_BUSY", 170)]
GENERAL = [("E_NOTIMPL", 0x80004001), ("E_POINTER", 0x80004003), ("E_ABORT", 0x80004004), ("E_FAIL", 0x80004005),
           ("E_PENDING", 0x8000000A), ("E_UNEXPECTED", 0x8000FFFF), ("RPC_E_CHANGED_MODE", 0x80010106),
           ("CO_E_NOTINITIALIZED", 0x800401F0)]
CASES = ([(n, make_hresult_nui(c)) for n, c in NUI] + [(n, hresult_from_win32(c)) for n, c in WIN32] + GENERAL)


@pytest.mark.parametrize("name, code", CASES, ids=[n for n, _ in CASES])
def test_every_sdk_error_name_has_its_value_and_a_fix(name, code):
    assert name in HRESULT_NAMES[code]
    signed = code - (1 << 32)
    text = hresult_text(signed)
    assert text.startswith(f"0x{code:08X} (") and name in text
    meaning = text.split(": ", 1)[1]
    assert len(meaning) > 10 and "\n" not in meaning


def test_the_user_facing_states_say_what_to_do():
    assert "power supply" in hresult_text(make_hresult_nui(639))
    assert "another program" in hresult_text(make_hresult_nui(9))
    assert "USB" in hresult_text(make_hresult_nui(20))
    assert hex(make_hresult_nui(639)) == "0x8301027f" and hex(make_hresult_nui(1413)) == "0x83010585"


def test_unknown_code_is_shown_bare():
    assert hresult_text(0x80001234) == "0x80001234"
