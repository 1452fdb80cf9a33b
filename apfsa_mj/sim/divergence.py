"""When the physics comes apart: MuJoCo's warnings, captured, and divergence detected.

A simulation *diverges* when a MuJoCo warning counter (``data.warning[i].number``)
increases or the UAV's position becomes non-finite. MuJoCo itself checks ``qpos``,
``qvel`` and ``qacc`` for NaN, infinity and huge values every step and counts a warning
(``mjWARN_BADQPOS``, ``mjWARN_BADQVEL``, ``mjWARN_BADQACC``); the world disables its
automatic reset, so the diverged state stays visible. :class:`DivergenceDetector`
notices either and keeps the reason; :func:`captured_warnings` keeps MuJoCo's warning
texts out of the terminal and out of ``MUJOCO_LOG.TXT``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from apfsa_mj.sim._mujoco import mujoco

__all__ = ["DivergenceDetector", "WarningCapture", "captured_warnings"]


class WarningCapture:
    """The block of :func:`captured_warnings`: MuJoCo's warning texts go to :attr:`texts`."""

    __slots__ = ("_previous", "texts")

    def __init__(self, texts: list[str]) -> None:
        self.texts = texts
        self._previous: Callable[[str], None] | None = None

    def __enter__(self) -> list[str]:
        self._previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self.texts.append)
        return self.texts

    def __exit__(self, *exc: object) -> None:
        mujoco.set_mju_user_warning(self._previous)


def captured_warnings(into: list[str] | None = None) -> WarningCapture:
    """Collect MuJoCo's warning texts in a list instead of printing and logging them.

    By default MuJoCo prints a warning (e.g. ``Nan, Inf or huge value in QACC``) to the
    terminal and appends it to ``MUJOCO_LOG.TXT`` in the working directory. Inside this
    block (``with captured_warnings() as texts:``) it is only appended to the list
    (``into``, or a new one); the previous handler comes back at the end. The handler
    is process-wide: use it around one flight at a time. A class rather than a
    generator: an environment enters it at every step.
    """
    return WarningCapture([] if into is None else into)


class DivergenceDetector:
    """Notices a new MuJoCo warning or a non-finite UAV position in one ``mjData``.

    Args:
        data: The simulation's data; its warning counters are read live.
        position: The ``qpos`` slice of the UAV's position [m].

    """

    def __init__(self, data: mujoco.MjData, position: slice) -> None:
        self._data = data
        self._position = data.qpos[position]  # a view
        self._warning_numbers = data.warning.number  # a live view
        self.reason = ""
        self._warnings: list[int] = self._warning_numbers.tolist()
        #: The warning counts at the last reset, as an array (compiled code compares them).
        self.baseline = np.array(self._warnings, dtype=np.int64)

    def reset(self) -> None:
        """Forget the reason; warnings counted so far are the new baseline."""
        self.reason = ""
        self._warnings = self._warning_numbers.tolist()
        self.baseline = np.array(self._warnings, dtype=np.int64)

    def check(self) -> bool:
        """Whether the physics diverged since the last :meth:`reset`; remember why.

        The reason goes to :attr:`reason`: ``"MuJoCo warning mjWARN_... at t = ... s"``
        (naming every warning counted since the data was reset) or ``"non-finite state
        at t = ... s"``.
        """
        warnings = self._warning_numbers
        if warnings.tolist() != self._warnings:
            names = [mujoco.mjtWarning(i).name for i in range(len(warnings)) if warnings[i] > 0]
            self.reason = f"MuJoCo warning {', '.join(names)} at t = {self._data.time:.3f} s"
            return True
        if not math.isfinite(sum(self._position.tolist())):
            self.reason = f"non-finite state at t = {self._data.time:.3f} s"
            return True
        return False
