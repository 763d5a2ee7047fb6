"""Private folders: made for this user only (mode 0700), and refused when someone else could have made them.

A fixed path in a shared folder (``/tmp/kinect_retarget_takes``) can be created
first by another local user, who then reads, replaces or links away every take
written there. ``private_folder`` creates each missing level with mode 0700 and
checks the last one: a real folder (not a link), owned by this user, which it
then makes 0700 if it was not.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import ConfigError


def private_folder(path: str | os.PathLike) -> Path:
    """``path`` as a folder only this user can enter; ``ConfigError`` saying why when it cannot be."""
    path = Path(path)
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    info = os.lstat(path)
    if stat.S_ISLNK(info.st_mode) or not stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"{path} is not a plain folder (a link?); refusing to keep takes there — "
                          "choose a take folder in the add-on preferences")
    if hasattr(os, "getuid") and info.st_uid != os.getuid():
        raise ConfigError(f"{path} belongs to another user; refusing to keep takes there — "
                          "choose a take folder in the add-on preferences")
    if os.name == "posix" and stat.S_IMODE(info.st_mode) != 0o700:
        os.chmod(path, 0o700)
    return path
