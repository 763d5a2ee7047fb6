"""The take fallback folder: private to this user (0700), never a link or someone else's folder."""

from __future__ import annotations

import os
import stat

import pytest

from kinect_retarget.errors import ConfigError
from kinect_retarget.io.paths import private_folder

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX modes and owners")


def _mode(path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def test_a_new_folder_is_made_for_this_user_only(tmp_path):
    folder = private_folder(tmp_path / "a" / "takes")
    assert folder.is_dir() and _mode(folder) == 0o700 and os.lstat(folder).st_uid == os.getuid()


def test_an_open_folder_of_ours_is_closed(tmp_path):
    (tmp_path / "takes").mkdir(mode=0o777)
    os.chmod(tmp_path / "takes", 0o777)
    assert _mode(private_folder(tmp_path / "takes")) == 0o700


def test_a_link_planted_in_its_place_is_refused(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "takes").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ConfigError, match="not a plain folder"):
        private_folder(tmp_path / "takes")


def test_a_folder_of_another_user_is_refused(tmp_path, monkeypatch):
    (tmp_path / "takes").mkdir()
    monkeypatch.setattr(os, "getuid", lambda: os.lstat(tmp_path / "takes").st_uid + 1)
    with pytest.raises(ConfigError, match="belongs to another user"):
        private_folder(tmp_path / "takes")
