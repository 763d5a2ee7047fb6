"""Command-line options that several device sources share (``--lib``, ``--first-frame-timeout``)."""

from __future__ import annotations

import argparse


def add_shared_option(parser: argparse.ArgumentParser, *flags: str, **kwargs) -> None:
    """``parser.add_argument(*flags, **kwargs)`` unless another source already added the same option."""
    try:
        parser.add_argument(*flags, **kwargs)
    except argparse.ArgumentError:
        pass


def add_lib_option(parser: argparse.ArgumentParser) -> None:
    """``--lib PATH``: the vendor library a device source loads instead of the SDK's default one."""
    add_shared_option(parser, "--lib", default=None, metavar="PATH",
                      help="device sources: the vendor library to load (Kinect20.dll for kinect2, the k4a library "
                           "for azure, Kinect10.dll for kinect1) instead of the SDK's default; the environment "
                           "variables KINECT_RETARGET_KINECT20_LIB, _K4A_LIB, _KINECT10_LIB do the same")


def add_first_frame_timeout(parser: argparse.ArgumentParser) -> None:
    add_shared_option(parser, "--first-frame-timeout", type=float, default=5.0, metavar="S",
                      help="device sources: give up when the opened sensor sends no frame for this long")
