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
from collections.abc import Iterator
from contextlib import contextmanager

from apfsa_mj.sim._mujoco import mujoco

__all__ = ["DivergenceDetector", "captured_warnings"]


@contextmanager
def captured_warnings() -> Iterator[list[str]]:
    """Collect MuJoCo's warning texts in a list instead of printing and logging them.

    By default MuJoCo prints a warning (e.g. ``Nan, Inf or huge value in QACC``) to the
    terminal and appends it to ``MUJOCO_LOG.TXT`` in the working directory. Inside this
    block it is only appended to the yielded list; the previous handler comes back at
    the end. The handler is process-wide: use it around one flight at a time.
    """
    texts: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(texts.append)
    try:
        yield texts
    finally:
        mujoco.set_mju_user_warning(previous)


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

    def reset(self) -> None:
        """Forget the reason; warnings counted so far are the new baseline."""
        self.reason = ""
        self._warnings = self._warning_numbers.tolist()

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
