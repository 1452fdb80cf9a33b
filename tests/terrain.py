"""Helpers for terrain tests: small heightfield scenes as JSON dicts and scenes."""

from __future__ import annotations

from typing import Any

import numpy as np

from apfsa_mj.scene import Scene, scene_from_dict


def ridge_elevation(rows: int = 21, cols: int = 31, cell: float = 2.0, peak: float = 12.0,
                    seed: int = 0) -> np.ndarray:
    """A ridge across x = 30 m with bumps (rows along y), >= 0."""
    rng = np.random.default_rng(seed)
    x = np.arange(cols) * cell
    y = np.arange(rows) * cell
    gx, gy = np.meshgrid(x, y)
    h = peak * np.exp(-((gx - 30.0) ** 2) / (2.0 * 6.0**2)) + 0.5 * np.sin(gy / 5.0) + 0.6
    h += 0.3 * rng.random(h.shape)
    return np.maximum(h, 0.0)


def ridge_dict(**changes: Any) -> dict[str, Any]:
    """A 60 x 40 m scene over :func:`ridge_elevation`: start and goal on either side."""
    data: dict[str, Any] = {
        "name": "ridge",
        "bounds": [[0.0, 0.0, 0.0], [60.0, 40.0, 30.0]],
        "uav_radius": 0.3,
        "start": [5.0, 20.0, 4.0],
        "goal": [55.0, 20.0, 4.0],
        "terrain": {"origin": [0.0, 0.0], "cell": 2.0,
                    "elevation": ridge_elevation().tolist()},
    }
    data.update(changes)
    return data


def ridge_scene(**changes: Any) -> Scene:
    """:func:`ridge_dict` as a validated scene."""
    return scene_from_dict(ridge_dict(**changes))
