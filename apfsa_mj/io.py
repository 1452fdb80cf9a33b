"""Small file utilities shared by every writer of results.

* :func:`atomic_write_text` and :func:`atomic_write_bytes`: a temporary file in the
  target's folder, flushed, ``fsync``-ed and renamed over the target, so that a reader
  never sees a half-written file. They never replace anything but a regular file
  (:func:`replace_refusal`), and a failure (a full disk, a folder that cannot be
  written) removes the temporary file and raises one
  :class:`~apfsa_mj.exceptions.OutputError` naming the file and the reason.
* :func:`replace_refusal`: why a path must not be replaced by an output, if it must not.
* :func:`exclusive_lock`: a lock file held by one process at a time (``flock``), for a
  folder that one run owns while it writes.
"""

from __future__ import annotations

import errno as errno_codes
import hashlib
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from apfsa_mj.exceptions import OutputError

__all__ = [
    "atomic_write_bytes",
    "atomic_write_chunks",
    "atomic_write_text",
    "exclusive_lock",
    "os_reason",
    "replace_refusal",
    "short_name",
]

# Longest file name the common file systems take (ext4, xfs, tmpfs, btrfs: 255 bytes).
_NAME_MAX = 255

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def os_reason(err: OSError) -> str:
    """The one-line reason of an OS error, e.g. ``No space left on device``."""
    return err.strerror or str(err) or type(err).__name__


def short_name(name: str, limit: int) -> str:
    """``name`` cut to at most ``limit`` characters, a short hash keeping it distinct."""
    if len(name) <= limit:
        return name
    digest = hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return f"{name[: max(1, limit - 9)]}-{digest}"


def replace_refusal(path: str | os.PathLike[str]) -> str | None:
    """Why an output must not replace ``path`` (None when it may).

    An output replaces only a regular file of this user, or creates a new one: never a
    symbolic link (the rename would replace the link, not what it names), a folder, a
    FIFO, a device or a socket, nor a file another user owns.
    """
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as err:
        return f"cannot be inspected ({os_reason(err)})"
    if stat.S_ISLNK(info.st_mode):
        return "is a symbolic link; outputs never replace one (name the file it points to)"
    for test, kind in _KINDS:
        if test(info.st_mode):
            return f"is {kind}, not a regular file; outputs only replace regular files"
    if not stat.S_ISREG(info.st_mode):
        return "is not a regular file; outputs only replace regular files"
    if hasattr(os, "geteuid") and info.st_uid != os.geteuid():
        return f"is owned by another user (uid {info.st_uid}); outputs never replace it"
    return None


def _umask() -> int:
    """The process's file-creation mask (read without changing it for long)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: str | os.PathLike[str], chunks: Iterable[bytes]) -> None:
    """Write ``chunks`` one after the other to a temporary file, then rename it to ``path``."""
    target = Path(path)
    refusal = replace_refusal(target)
    if refusal is not None:
        raise OutputError(f"{target}: {refusal}")
    # The temporary name fits the file system's name limit whatever the target's is.
    prefix = "." + short_name(target.name, _NAME_MAX - 24) + "."
    try:
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=target.parent)
    except OSError as err:
        raise OutputError(f"{target}: cannot write there ({os_reason(err)})",
                          err.errno) from None
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            for chunk in chunks:
                handle.write(chunk)
            handle.flush()
            os.fsync(handle.fileno())
        # Checked again just before the rename: nothing but a regular file is replaced.
        refusal = replace_refusal(target)
        if refusal is not None:
            raise OutputError(f"{target}: {refusal}")
        os.replace(tmp, target)
    except OutputError:
        Path(tmp).unlink(missing_ok=True)
        raise
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"{target}: cannot write ({os_reason(err)})", err.errno) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file and a rename.

    A reader never sees a half-written file, and an interrupted or failed write leaves
    the old content (or nothing) in place, with no temporary file left behind.

    Raises:
        OutputError: When ``path`` is not a regular file of this user (a symbolic link,
            a FIFO, a device, ...), or it cannot be written (a full disk, a read-only
            or unwritable folder, a name too long); the message names the file.
    """
    _atomic_write(path, (text.encode("utf-8"),))


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` as :func:`atomic_write_text` does.

    Raises:
        OutputError: As :func:`atomic_write_text`.
    """
    _atomic_write(path, (data,))


def atomic_write_chunks(path: str | os.PathLike[str], chunks: Iterable[str]) -> None:
    """Write the text ``chunks`` (UTF-8) one after the other to ``path``, atomically.

    As :func:`atomic_write_text`, but the text never has to be in memory at once: a
    long table is written as it is formatted.

    Raises:
        OutputError: As :func:`atomic_write_text`.
    """
    _atomic_write(path, (chunk.encode("utf-8") for chunk in chunks))


@contextmanager
def exclusive_lock(path: str | os.PathLike[str], what: str) -> Iterator[None]:
    """Hold the lock file ``path`` for the block; one process at a time.

    The lock is an ``flock`` on the file, so it ends with the process however that
    ends (a SIGKILL included); the file holds the holder's process id and is removed
    when the block ends. A lock file left by a killed process is taken over.

    Args:
        path: The lock file (its folder must exist).
        what: What the lock guards, for the message (e.g. ``--out runs/a``).

    Raises:
        OutputError: When another process holds it (naming that process), or the lock
            file cannot be created.
    """
    import fcntl  # POSIX; imported here so that the module loads everywhere

    lock = Path(path)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as err:
            raise OutputError(f"{what}: cannot create the lock file {lock} "
                              f"({os_reason(err)})", err.errno) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = ""
            with suppress(OSError):
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            if err.errno in (errno_codes.EWOULDBLOCK, errno_codes.EAGAIN, errno_codes.EACCES):
                who = f"process {holder}" if holder.isdigit() else "another process"
                raise OutputError(f"{what}: {who} is writing there; wait until it ends or "
                                  "choose another folder") from None
            raise OutputError(f"{what}: cannot lock {lock} ({os_reason(err)})",
                              err.errno) from None
        # The previous holder may have removed the file between our open and our flock:
        # then we hold a lock on a file nobody else can see, so open it again.
        try:
            current = os.stat(lock)
            opened = os.fstat(fd)
            same = (current.st_dev, current.st_ino) == (opened.st_dev, opened.st_ino)
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield
    finally:
        try:
            lock.unlink(missing_ok=True)  # while still holding the lock: see above
        finally:
            os.close(fd)
