"""Still images written to disk (PNG through mediapy)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["write_png"]


def write_png(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write ``image`` (H, W, 3) uint8 as a PNG through a temporary file and a rename.

    Returns:
        The written path.
    """
    import mediapy

    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".png", dir=target.parent)
    os.close(fd)
    try:
        mediapy.write_image(tmp, image, fmt="png")
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
