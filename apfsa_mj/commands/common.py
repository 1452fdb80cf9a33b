"""Argument helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from apfsa_mj.exceptions import ConfigError


def output_file(text: str, option: str = "--out") -> Path:
    """Check that ``text`` names a file that can be written; return it as a Path.

    The check happens before any work, so a bad ``--out`` costs nothing and writes
    nothing.

    Raises:
        ConfigError: When the path is a directory, or its folder is missing or not
            writable.
    """
    path = Path(text)
    if path.is_dir():
        raise ConfigError(f"{option} {text}: is a directory, expected a file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"{option} {text}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"{option} {text}: folder {parent} is not writable")
    return path


def output_dir(text: str, option: str = "--out") -> Path:
    """Check that ``text`` is, or can be created as, a writable folder; return it.

    The folder itself is not created here.

    Raises:
        ConfigError: When the path is an existing file or sits under a file, or the
            nearest existing ancestor is not writable.
    """
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {text}: is a file, expected a folder")
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise ConfigError(f"{option} {text}: {probe} is a file, expected a folder")
    if not os.access(probe, os.W_OK):
        raise ConfigError(f"{option} {text}: {probe} is not writable")
    return path


def non_negative_int(text: str) -> int:
    """Argparse type: an integer >= 0 (seeds, counts)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def positive_int(text: str) -> int:
    """Argparse type: an integer >= 1."""
    value = non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def positive_float(text: str) -> float:
    """Argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0.0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value
