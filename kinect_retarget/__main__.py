"""Entry point of ``python -m kinect_retarget``."""

import sys

from .cli import main

sys.exit(main())
