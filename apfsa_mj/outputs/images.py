"""Still images written to disk (PNG, encoded with Pillow as mediapy does)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from apfsa_mj.io import atomic_write_bytes

__all__ = ["write_png"]


def write_png(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write ``image`` (H, W, 3) uint8 as a PNG, encoded in memory and written atomically.

    Returns:
        The written path.

    Raises:
        OutputError: When the file cannot be written or ``path`` is not a regular file
            outputs may replace (:func:`apfsa_mj.io.atomic_write_bytes`).
    """
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(buffer, format="png")
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)
