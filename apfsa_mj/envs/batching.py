"""Joining vector environments' batches: observations, actions and infos.

A vector environment made of parts (:class:`~apfsa_mj.envs.vector.CallerVectorEnv`,
:class:`~apfsa_mj.envs.shared_vector.SharedMemoryVectorEnv`) returns what one vector
environment of all its environments would: these functions join the parts' batches.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector.utils import concatenate, create_empty_array

__all__ = ["batched", "merged_infos"]


def batched(space: gymnasium.spaces.Space[Any], items: list[Any]) -> Any:
    """``items`` (elements of ``space``) as one new batch."""
    out: Any = create_empty_array(space, n=len(items), fn=np.zeros)
    return concatenate(space, items, out)


def _filler(like: np.ndarray, n: int) -> np.ndarray:
    """``n`` rows of nothing shaped and typed like ``like``'s (None for objects)."""
    if like.dtype == object:
        return np.full((n, *like.shape[1:]), None, dtype=object)
    return np.zeros((n, *like.shape[1:]), dtype=like.dtype)


def merged_infos(
    first: dict[str, Any], n_first: int, second: dict[str, Any], n_second: int
) -> dict[str, Any]:
    """Two vector environments' batched ``infos`` as those of one of ``n_first + n_second``.

    Each key's values and ``_key`` mask are the first batch's followed by the second's;
    a key that only one side has gets empty rows (and a false mask) for the other,
    nested dicts the same way: what ``VectorEnv._add_info`` builds for all of them.
    (It runs at every step of a vector environment with environments in the caller:
    nothing is allocated but the joined arrays and a missing side's rows.)
    """
    out: dict[str, Any] = {}
    order = first if first.keys() == second.keys() else dict.fromkeys([*first, *second])
    for key in order:
        if key.startswith("_"):
            continue
        a, b = first.get(key), second.get(key)
        if isinstance(a, dict) or isinstance(b, dict):
            out[key] = merged_infos(a or {}, n_first, b or {}, n_second)
        elif a is not None and b is not None:
            out[key] = np.concatenate((a, b))
        else:
            like = a if a is not None else b
            assert like is not None  # the key came from one side
            a_rows = a if a is not None else _filler(like, n_first)
            b_rows = b if b is not None else _filler(like, n_second)
            out[key] = np.concatenate((a_rows, b_rows))
        mask = f"_{key}"
        a_mask, b_mask = first.get(mask), second.get(mask)
        out[mask] = np.concatenate((
            a_mask if a_mask is not None else np.zeros(n_first, dtype=np.bool_),
            b_mask if b_mask is not None else np.zeros(n_second, dtype=np.bool_),
        ))
    return out
