"""Live and recorded sources of body frames; each one a ``Source`` subclass in its own module.

``SOURCES`` names the module of each ``--source NAME``; a module is imported only
when its source is used, so a missing vendor SDK breaks nothing else.
"""

SOURCES = {
    "replay": "replay",
    "osc": "osc",
    "tcp": "tcp",
    "kinect2": "kinect2",
    "azure": "azure",
    "kinect1": "kinect1",
}
