"""Argument helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import TextIO

from apfsa_mj.exceptions import ConfigError, OutputError
from apfsa_mj.io import exclusive_lock, os_reason, replace_refusal, short_name


def output_file(
    text: str, option: str = "--out", inputs: Sequence[str | os.PathLike[str]] = ()
) -> Path:
    """Check that ``text`` names a file that can be written; return it as a Path.

    The check happens before any work, so a bad ``--out`` costs nothing and writes
    nothing. An output replaces only a regular file of this user
    (:func:`apfsa_mj.io.replace_refusal`), never the command's input.

    Args:
        text: The path given.
        option: The option that gave it, for the messages.
        inputs: Files the command reads; the output must not be one of them.

    Raises:
        ConfigError: When the path is a directory, a symbolic link, a FIFO, a device or
            another user's file, one of ``inputs``, or its folder is missing or not
            writable.
    """
    try:
        return _output_file(text, option, inputs)
    except OSError as err:  # e.g. a name too long: pathlib's checks raise it
        raise ConfigError(f"{option} {text}: cannot be written ({os_reason(err)})") from None


def _output_file(text: str, option: str, inputs: Sequence[str | os.PathLike[str]]) -> Path:
    path = Path(text)
    if path.is_dir() and not path.is_symlink():
        raise ConfigError(f"{option} {text}: is a directory, expected a file")
    refusal = replace_refusal(path)
    if refusal is not None:
        raise ConfigError(f"{option} {text}: {refusal}")
    for item in inputs:
        try:
            same = path.exists() and os.path.samefile(path, item)
        except OSError:
            same = False
        if same:
            raise ConfigError(f"{option} {text}: is the input file; choose another output")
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
    try:
        return _output_dir(text, option)
    except OSError as err:  # e.g. a name too long: pathlib's checks raise it
        raise ConfigError(f"{option} {text}: cannot be written ({os_reason(err)})") from None


def _output_dir(text: str, option: str) -> Path:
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


@contextmanager
def locked_folder(out: Path, option: str = "--out") -> Iterator[Path]:
    """Create the folder ``out`` (with its parents) and own it for the block.

    A lock file beside it (``.<name>.lock``, :func:`apfsa_mj.io.exclusive_lock`) is
    held, so that a second bench or sweep on the same folder gets one line instead of
    interleaving its rows with this one's.

    Raises:
        OutputError: When another process holds the folder, or it cannot be created.
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{option} {out}: cannot write there ({os_reason(err)})",
                          err.errno) from None
    absolute = Path(os.path.abspath(out))
    name = short_name(absolute.name or "out", 200)
    with exclusive_lock(absolute.parent / f".{name}.lock", f"{option} {out}"):
        yield out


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


class ProgressLine:
    """A one-line progress display on a stream (stderr by default).

    On a terminal the line is redrawn in place at most every ``interval_s``; elsewhere
    (a log file, a pipe) a line is written at most every ``log_interval_s``. The first
    and the final update are always shown.
    """

    def __init__(
        self,
        stream: TextIO | None = None,
        interval_s: float = 0.1,
        log_interval_s: float = 5.0,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.interval_s = interval_s if self.tty else log_interval_s
        self._last = -math.inf
        self._width = 0

    def show(self, text: str, final: bool = False) -> None:
        """Show ``text`` (throttled unless ``final``)."""
        now = time.monotonic()
        if not final and now - self._last < self.interval_s:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r" + text + " " * max(0, self._width - len(text)))
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line (on a terminal)."""
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0


class StopSignals:
    """Counts SIGINT and SIGTERM while installed, for long work that stops in order.

    Long commands poll it (``stop()`` is the number of requests) and finish what they
    can: the flight ends and its files are written, a benchmark keeps its finished
    rows. ``message``, when given, is printed on stderr at each signal.
    """

    def __init__(self, message: str | None = None) -> None:
        self.message = message
        self.received: list[int] = []

    def __call__(self) -> int:
        """How many stop requests arrived."""
        return len(self.received)

    @property
    def exit_status(self) -> int:
        """``128 + signal number`` of the first request (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.received[0]

    @property
    def name(self) -> str:
        """Name of the first signal received (``""`` if none)."""
        return signal.Signals(self.received[0]).name if self.received else ""

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self.received.append(signum)
        if self.message:
            print(f"\napfsa-mj: {signal.Signals(signum).name} received, {self.message}",
                  file=sys.stderr)

    @contextmanager
    def installed(self) -> Iterator[StopSignals]:
        """Handle SIGINT and SIGTERM inside the block, then restore the old handlers."""
        previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, signal.SIG_DFL if handler is None else handler)
