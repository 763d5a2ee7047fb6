"""Entry point of ``python -m kinect_retarget.reader`` (the reader subprocess, docs/FORMATS.md)."""

import os

from .main import main

code = main()
# os._exit, not sys.exit: a daemon thread may sit in a blocking read of stdin, in a vendor SDK or
# in a write to a pipe nobody reads any more, and a normal interpreter shutdown (which flushes
# stdout) would wait on it for ever. Nothing is lost: every protocol line and log record is
# flushed as it is written.
os._exit(code)
