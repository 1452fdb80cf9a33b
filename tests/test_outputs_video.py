"""Encoding a video (``apfsa_mj.outputs.video``): frames to MP4, atomically, stoppable."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import mediapy
import numpy as np
import pytest

from apfsa_mj.outputs.video import configure_ffmpeg, write_video
from apfsa_mj.sim.rendering import frame_indices
from tests.flight import RecordedRun

SHAPE = (48, 64)


def gradient_frames(n: int) -> list[np.ndarray]:
    """``n`` distinct frames: a horizontal gradient whose brightness grows with the index."""
    ramp = np.linspace(0, 200, SHAPE[1], dtype=np.float64)
    return [
        np.repeat(np.clip(ramp + 5 * k, 0, 255)[None, :, None], SHAPE[0], axis=0)
        .repeat(3, axis=2)
        .astype(np.uint8)
        for k in range(n)
    ]


def read(path: Path) -> np.ndarray:
    configure_ffmpeg()
    return np.asarray(mediapy.read_video(str(path)))


def test_frames_are_encoded_in_order_at_the_given_rate(tmp_path: Path) -> None:
    frames = gradient_frames(6)
    progress: list[tuple[int, int]] = []
    path = write_video(
        iter(frames),
        tmp_path / "v.mp4",
        shape=SHAPE,
        fps=10,
        total=6,
        progress=lambda done, total: progress.append((done, total)),
    )
    assert path == tmp_path / "v.mp4"
    assert progress == [(k, 6) for k in range(1, 7)]
    video = read(path)
    assert video.shape == (6, *SHAPE, 3)
    assert mediapy.read_video(str(path)).metadata.fps == pytest.approx(10)
    # Lossy, but each decoded frame is nearest to the frame it was made from.
    for k, decoded in enumerate(video):
        errors = [np.abs(decoded.astype(float) - f).mean() for f in frames]
        assert int(np.argmin(errors)) == k and errors[k] < 3.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_a_stop_closes_the_video_with_the_frames_so_far_but_never_none(tmp_path: Path) -> None:
    pulled = [0]

    def lazy() -> Iterator[np.ndarray]:
        for frame in gradient_frames(10):
            pulled[0] += 1
            yield frame

    polls = [0]

    def stop_after_three() -> bool:
        polls[0] += 1
        return polls[0] > 3

    write_video(
        lazy(), tmp_path / "a.mp4", shape=SHAPE, fps=5, total=10, should_stop=stop_after_three
    )
    assert len(read(tmp_path / "a.mp4")) == 3
    assert pulled[0] == 3  # no frame is rendered after the stop
    write_video(
        iter(gradient_frames(10)),
        tmp_path / "b.mp4",
        shape=SHAPE,
        fps=5,
        total=10,
        should_stop=lambda: True,
    )
    assert len(read(tmp_path / "b.mp4")) == 1


def test_a_failure_while_encoding_leaves_no_file(tmp_path: Path) -> None:
    def broken() -> Iterator[np.ndarray]:
        yield from gradient_frames(2)
        raise RuntimeError("no more frames")

    with pytest.raises(RuntimeError, match="no more frames"):
        write_video(broken(), tmp_path / "v.mp4", shape=SHAPE, fps=5, total=4)
    assert list(tmp_path.iterdir()) == []


def test_video_has_the_expected_frames_and_size(recorded: RecordedRun) -> None:
    out, metrics = recorded.out, recorded.metrics
    configure_ffmpeg()
    video = mediapy.read_video(str(out / "video.mp4"))
    t = np.arange(metrics["control_steps"]) * 0.01
    assert video.shape == (len(frame_indices(t, 10)), 480, 1280, 3)
    assert video.metadata.fps == pytest.approx(10)
    assert video[-1].std() > 10  # a picture, not a blank frame
