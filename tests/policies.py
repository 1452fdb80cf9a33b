"""Small policies for the environment's tests (loaded by name, ``tests.policies:...``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


def straight(env: Any, speed: float = 3.0) -> Any:
    """Fly straight at the goal at ``speed`` [m/s], slowing down within 3 m of it."""
    def act(obs: Any, info: Mapping[str, Any]) -> np.ndarray:
        goal = env.unwrapped.scene.goal_array
        to_goal = goal - np.asarray(info["position"])
        distance = float(np.linalg.norm(to_goal))
        v = to_goal * min(speed / max(distance, 1e-9), 1.0)
        return np.array([*v, 0.0])

    return act


def crashing(env: Any, after: int = 3) -> Any:
    """A policy that raises at its ``after``-th call (an error row of the evaluation)."""
    calls = [0]

    def act(obs: Any, info: Mapping[str, Any]) -> np.ndarray:
        calls[0] += 1
        if calls[0] > after:
            raise RuntimeError("policy broke")
        return np.zeros(4)

    return act


NOT_CALLABLE = 3
