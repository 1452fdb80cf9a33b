"""APF-SA of Mao et al. (Section III-B, C): modified fields plus simulated-annealing escape.

The attraction is strengthened near the goal (eq. 12), the repulsion is scaled by
``rho_g^mu`` so that it vanishes at the goal (eqs. 13-16), and a local minimum is left by
the simulated annealing of Algorithm 1
(:class:`~apfsa_mj.planners.escape.SimulatedAnnealingEscape`, Metropolis rule
:func:`~apfsa_mj.planners.escape.metropolis_accept`). The stepping itself is the shared
:class:`~apfsa_mj.planners.potential.PotentialFieldStepper`. A variant changes the escape
by overriding :meth:`ApfsaPlanner.make_escape`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from apfsa_mj.config import require
from apfsa_mj.planners.escape import (
    EscapeStrategy,
    SimulatedAnnealingEscape,
    metropolis_accept,
)
from apfsa_mj.planners.fields import ModifiedField, PotentialField
from apfsa_mj.planners.potential import PotentialFieldParams, PotentialFieldPlanner
from apfsa_mj.scene import Scene

__all__ = ["ApfsaParams", "ApfsaPlanner", "SimulatedAnnealingEscape", "metropolis_accept"]


@dataclass(frozen=True)
class ApfsaParams(PotentialFieldParams):
    """Parameters of APF-SA: those of :class:`PotentialFieldParams` plus the paper's own.

    Attributes:
        beta: Repulsive gain ``beta`` [pu m^(2-mu)] of the modified repulsion.
        mu: Goal-distance exponent ``mu`` of eq. (13) (> 0). With ``mu = 1`` the ratio of
            repulsion (``F_rep1``) to attraction does not depend on the distance to the
            goal, so obstacles are avoided alike along the whole route, and the
            repulsive potential vanishes linearly at the goal.
        eps: Step-size impact factor ``eps`` of eq. (12) (>= 0): the attraction is raised
            by ``eta exp(-(rho_g - eps ds))``, about ``eta e^(eps ds)`` at the goal.
        t0: Initial SA temperature ``T0`` [pu], > ``t_min``. The default, 10, is about
            ``eta sa_radius^2 / 2``, the rise of ``U_att`` for a sideways move of the SA
            radius: such moves are often accepted, moves back towards the start (which
            cost about ``eta rho_g`` per metre) rarely.
        t_min: Temperature [pu] below which annealing gives up; with ``alpha = 0.95``,
            ``t0 / t_min = 1000`` allows 135 temperature levels over the whole flight.
        alpha: Cooling factor ``alpha`` of eq. (18), in (0.85, 1).
        sa_radius: Radius [m] of the ball SA candidates are drawn in.
        sa_candidates: Candidates drawn per temperature level (>= 1).
        sa_clearance: Clearance [m] an SA candidate and its straight segment from the
            UAV must keep (>= 0): the paper rejects points "in the obstacle region";
            this margin keeps escape targets from grazing obstacles.

    """

    beta: float = 1.0
    mu: float = 1.0
    eps: float = 1.0
    t0: float = 10.0
    t_min: float = 0.01
    alpha: float = 0.95
    sa_radius: float = 5.0
    sa_candidates: int = 10
    sa_clearance: float = 0.25

    def __post_init__(self) -> None:
        """Check every value's range (the shared ones first)."""
        super().__post_init__()
        require(self.mu > 0.0, f"mu = {self.mu} must be > 0")
        require(self.eps >= 0.0, f"eps = {self.eps} must be >= 0")
        require(self.t_min > 0.0, f"t_min = {self.t_min} must be > 0")
        require(self.t0 > self.t_min, f"t0 = {self.t0} must be > t_min = {self.t_min}")
        require(0.85 < self.alpha < 1.0, f"alpha = {self.alpha} must be in (0.85, 1)")
        require(self.sa_radius > 0.0, f"sa_radius = {self.sa_radius} must be > 0")
        require(self.sa_candidates >= 1, f"sa_candidates = {self.sa_candidates} must be >= 1")
        require(self.sa_clearance >= 0.0, f"sa_clearance = {self.sa_clearance} must be >= 0")


class ApfsaPlanner(PotentialFieldPlanner):
    """APF-SA: modified fields, fixed steps, simulated-annealing escape from local minima.

    Args:
        scene: The scene.
        params: Its parameters (defaults when omitted).

    """

    name: ClassVar[str] = "apfsa"
    params: ApfsaParams

    def __init__(self, scene: Scene, params: ApfsaParams | None = None) -> None:
        super().__init__(scene, params if params is not None else ApfsaParams())

    def make_field(self) -> PotentialField:
        """Return the paper's modified fields, eqs. (12)-(16)."""
        p = self.params
        return ModifiedField(eta=p.eta, beta=p.beta, rho0=p.rho0, mu=p.mu, eps=p.eps, ds=p.ds)

    def make_escape(self) -> EscapeStrategy:
        """Return a fresh simulated-annealing escape (Algorithm 1) at temperature ``t0``."""
        p = self.params
        return SimulatedAnnealingEscape(
            t0=p.t0, t_min=p.t_min, alpha=p.alpha, radius=p.sa_radius,
            candidates=p.sa_candidates, min_clearance=p.sa_clearance,
        )
