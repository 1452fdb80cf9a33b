"""Classic artificial potential field (Khatib 1986), the paper's baseline (Section III-A).

Attraction ``U_att = 1/2 eta rho_g^2`` (eqs. 9-10) and, per obstacle, repulsion
``U_rep = 1/2 beta (1/rho - 1/rho0)^2`` inside ``rho0`` (eq. 11), stepped with the shared
:class:`~apfsa_mj.planners.potential.PotentialFieldStepper`. It has no escape: when the
forces cancel or the UAV stops making progress it reports
:data:`~apfsa_mj.outcomes.STUCK`; when its next step would collide, it reports
:data:`~apfsa_mj.outcomes.BLOCKED`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from apfsa_mj.planners.fields import ClassicField, PotentialField
from apfsa_mj.planners.potential import PotentialFieldParams, PotentialFieldPlanner
from apfsa_mj.scene import Scene

__all__ = ["ApfParams", "ApfPlanner"]


@dataclass(frozen=True)
class ApfParams(PotentialFieldParams):
    """Parameters of classic APF (those of :class:`PotentialFieldParams`).

    Attributes:
        beta: Repulsive gain ``beta`` [pu m^2] of eq. (11). With the classic field the
            ratio of repulsion to attraction falls as ``1 / rho_g``; the default, 125,
            equals APF-SA's default repulsion (``beta = 1``, ``mu = 1``) at 125 m from the
            goal, the middle of the paper's 250 m diagonal, so both planners avoid
            obstacles alike there.

    """

    beta: float = 125.0


class ApfPlanner(PotentialFieldPlanner):
    """Classic APF: fixed steps along ``F_att + F_rep``; stops when trapped.

    Args:
        scene: The scene.
        params: Its parameters (defaults when omitted).

    """

    name: ClassVar[str] = "apf"

    def __init__(self, scene: Scene, params: ApfParams | None = None) -> None:
        super().__init__(scene, params if params is not None else ApfParams())

    def make_field(self) -> PotentialField:
        """Khatib's classic fields, eqs. (9)-(11)."""
        p = self.params
        return ClassicField(eta=p.eta, beta=p.beta, rho0=p.rho0)
