"""Tests of apfsa_mj.io: atomic writes that never clobber, fail as one error, and the lock."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from apfsa_mj.exceptions import ApfsaError, OutputError
from apfsa_mj.io import (
    atomic_write_bytes,
    atomic_write_text,
    exclusive_lock,
    replace_refusal,
    short_name,
)


def test_an_atomic_write_replaces_a_regular_file_and_leaves_nothing_else(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    target.write_text("old")
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"


def test_outputs_never_replace_links_fifos_devices_or_folders(tmp_path: Path) -> None:
    real = tmp_path / "real.json"
    real.write_text("keep")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    cases = {
        link: "is a symbolic link",
        fifo: "is a FIFO, not a regular file",
        Path("/dev/null"): "is a character device",
        tmp_path: "is a folder",
    }
    for path, reason in cases.items():
        assert reason in (replace_refusal(path) or "")
        with pytest.raises(OutputError, match=reason):
            atomic_write_text(path, "clobbered")
    assert link.is_symlink() and real.read_text() == "keep"
    assert fifo.exists() and not fifo.is_file()
    assert replace_refusal(tmp_path / "new.json") is None
    assert replace_refusal(real) is None


def test_a_full_disk_is_one_error_naming_the_file_and_no_temporary_is_left(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "metrics.json"
    target.write_text("previous")

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("apfsa_mj.io.os.fsync", full)
    with pytest.raises(OutputError) as caught:
        atomic_write_text(target, "x" * 10_000)
    assert str(caught.value) == f"{target}: cannot write (No space left on device)"
    assert caught.value.errno == errno.ENOSPC
    assert isinstance(caught.value, ApfsaError) and isinstance(caught.value, OSError)
    assert target.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_a_write_into_a_folder_that_cannot_take_files_is_one_error() -> None:
    with pytest.raises(OutputError, match=r"/proc/x\.json: cannot write there"):
        atomic_write_text("/proc/x.json", "{}")


def test_long_names_get_temporaries_within_the_name_limit(tmp_path: Path) -> None:
    name = "n" * 250 + ".csv"  # 254 bytes: the file itself fits, ".name.xxx.tmp" would not
    atomic_write_text(tmp_path / name, "ok")
    assert (tmp_path / name).read_text() == "ok"
    short = short_name("a" * 300, 60)
    assert len(short) == 60 and short != short_name("a" * 299 + "b", 60)
    assert short_name("abc", 60) == "abc"


def test_the_lock_is_one_process_s_and_is_removed_after(tmp_path: Path) -> None:
    lock = tmp_path / ".run.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", (
            "import sys, time\n"
            "from apfsa_mj.io import exclusive_lock\n"
            f"with exclusive_lock({str(lock)!r}, 'x'):\n"
            "    print('held', flush=True)\n"
            "    time.sleep(60)\n"
        )],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        refused = rf"--out a: process {holder.pid} is writing there"
        with pytest.raises(OutputError, match=refused), exclusive_lock(lock, "--out a"):
            pass
        holder.send_signal(signal.SIGKILL)  # no clean-up: the lock file stays behind
        holder.wait(timeout=30)
        assert lock.exists()
        with exclusive_lock(lock, "--out a"):  # the kernel released the dead holder's lock
            assert lock.read_text().strip() == str(os.getpid())
        assert not lock.exists()
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()


def test_the_lock_is_free_again_once_its_block_ends(tmp_path: Path) -> None:
    lock = tmp_path / ".lock"
    started = time.monotonic()
    for _ in range(3):
        with exclusive_lock(lock, "x"):
            assert lock.exists()
    assert not lock.exists() and time.monotonic() - started < 5.0
