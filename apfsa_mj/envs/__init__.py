"""A Gymnasium environment over the forests, the quadrotor and the contact sensors of ``fly``.

Needs the optional extra ``apfsa-mj[gym]`` (Gymnasium; no learning library). Importing
this package registers :data:`~apfsa_mj.envs.forest_nav.ENV_ID`::

    import gymnasium
    import apfsa_mj.envs

    env = gymnasium.make("apfsa_mj/ForestNav-v0", scene="forest")  # forest:SEED per reset

One concept per module:

* :mod:`~apfsa_mj.envs.config`: the settings (``EnvConfig``, ``ObservationConfig``,
  ``RewardConfig``);
* :mod:`~apfsa_mj.envs.actions`: the velocity and motor actions, as the flight loop's
  guidance and controller;
* :mod:`~apfsa_mj.envs.observation`: the observation and action spaces;
* :mod:`~apfsa_mj.envs.forest_nav`: :class:`ForestNavEnv`;
* :mod:`~apfsa_mj.envs.expert`: :class:`GuidancePolicy`, APF-SA as a policy;
* :mod:`~apfsa_mj.envs.evaluate`: :func:`evaluate_policy`, episodes of any policy
  summarised with the bench's statistics (``apfsa-mj evaluate-policy``);
* :mod:`~apfsa_mj.envs.vector`: :func:`make_vector_env`, an ``AsyncVectorEnv`` whose
  workers each keep to one core and whose waits poll before they block, or some of
  the environments in the calling process (``in_caller=``), its lock steps through
  pipes or shared memory (``exchange=``);
* :mod:`~apfsa_mj.envs.spin`: the waits that poll (``SpinWaitConnection``);
* :mod:`~apfsa_mj.envs.shared_step`: lock steps through shared memory
  (``SharedStepVectorEnv``);
* :mod:`~apfsa_mj.envs.batching`: joining vector environments' batches and infos.
"""

from __future__ import annotations

import gymnasium

from apfsa_mj.envs.config import EnvConfig, ObservationConfig, RewardConfig
from apfsa_mj.envs.expert import GuidancePolicy
from apfsa_mj.envs.forest_nav import ENV_ID, ForestNavEnv
from apfsa_mj.envs.vector import make_vector_env

__all__ = [
    "ENV_ID",
    "EnvConfig",
    "ForestNavEnv",
    "GuidancePolicy",
    "ObservationConfig",
    "RewardConfig",
    "make_vector_env",
]

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="apfsa_mj.envs.forest_nav:ForestNavEnv")
