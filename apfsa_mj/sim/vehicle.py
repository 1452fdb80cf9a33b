"""The quadrotor of a compiled world: its parameters as the controller sees them, and its faults.

``models/quadrotor.xml`` is the single source of the vehicle's numbers. This module reads
them back from a compiled world model (:func:`vehicle_params`, the nominal vehicle the
controller is given) and builds the vehicle faults of
:class:`~apfsa_mj.scene.disturbances.Disturbances` into a copy of that model
(:func:`with_faults`, the vehicle the physics flies), so that the controller does not
know about them:

* a weakened motor's gear (thrust and reaction torque per unit of command) is scaled by
  its ``thrust_scale``;
* every body of the UAV gets ``1 + payload_mass_error`` times its mass and inertia.

The motor lag is part of the vehicle too, but it adds a state (the thrust of each
rotor), so it is built into the world's spec before it is compiled
(:func:`with_motor_lag`): each motor becomes a first-order filter, MuJoCo's actuator
dynamics ``dyntype="filterexact"`` with ``dynprm = tau``, so the thrust ``T`` follows the
command ``u`` as ``dT/dt = (u - T) / tau``, integrated exactly over each physics step:
``T(t + dt) = u + (T(t) - u) exp(-dt / tau)``. The controller is not told.
"""

from __future__ import annotations

import copy

import numpy as np

from apfsa_mj import constants
from apfsa_mj.exceptions import ConfigError
from apfsa_mj.scene.disturbances import Disturbances
from apfsa_mj.sim._mujoco import mujoco
from apfsa_mj.sim.world import uav_name
from controllers.vehicle import VehicleParams

__all__ = ["subtree_bodies", "uav_mass", "vehicle_params", "with_faults", "with_motor_lag"]


def subtree_bodies(model: mujoco.MjModel, root: int) -> list[int]:
    """Ids of the body ``root`` and all its descendants, in increasing order."""
    out = []
    for body in range(model.nbody):
        b = body
        while b > 0 and b != root:
            b = int(model.body_parentid[b])
        if b == root:
            out.append(body)
    return out


def uav_mass(model: mujoco.MjModel) -> float:
    """Mass of the UAV in ``model`` [kg]: the subtree mass of its body."""
    return float(model.body_subtreemass[model.body(uav_name(constants.UAV_BODY)).id])


def vehicle_params(model: mujoco.MjModel) -> VehicleParams:
    """Read the quadrotor's physical parameters from a compiled world model.

    The model is evaluated at the ``hover`` keyframe; every quantity is then expressed
    in the UAV body frame:

    * ``mass`` = subtree mass of the UAV body, ``com`` its centre of mass;
    * ``inertia`` = sum over the UAV's bodies of ``R_b I_b R_b^T + m_b (|d|^2 1 - d d^T)``
      with ``d`` the body's centre of mass relative to ``com``;
    * rotor ``i`` from motor ``i`` (a site transmission with gear ``(g_f, g_t)``):
      ``thrust_per_ctrl = |g_f|``, axis ``a = R_s g_f / |g_f|``, position = site
      position relative to ``com``, ``yaw_coefficient = (R_s g_t . a) / |g_f|``;
      thrust range = ``ctrlrange * |g_f|``;
    * ``gravity`` = ``model.opt.gravity``.

    Raises:
        ValueError: When an element the controller needs is missing or not a thrust
            motor with a control range.

    """
    data = mujoco.MjData(model)
    try:
        key = model.key(uav_name(constants.UAV_HOVER_KEY)).id
        root = model.body(uav_name(constants.UAV_BODY)).id
    except KeyError as err:
        raise ValueError(f"the model lacks a quadrotor element: {err}") from None
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)
    rot_body = data.xmat[root].reshape(3, 3)
    com_world = data.subtree_com[root].copy()
    inertia_world = np.zeros((3, 3))
    for body in subtree_bodies(model, root):
        rot = data.ximat[body].reshape(3, 3)
        mass = float(model.body_mass[body])
        offset = data.xipos[body] - com_world
        inertia_world += rot @ np.diag(model.body_inertia[body]) @ rot.T
        inertia_world += mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    positions, axes, yaw, gains, lo, hi = [], [], [], [], [], []
    for motor in constants.UAV_MOTORS:
        try:
            act = model.actuator(uav_name(motor))
        except KeyError:
            raise ValueError(f"the model has no actuator {uav_name(motor)!r}") from None
        if int(act.trntype[0]) != int(mujoco.mjtTrn.mjTRN_SITE):
            raise ValueError(f"actuator {act.name!r} must act on a site")
        if not model.actuator_ctrllimited[act.id]:
            raise ValueError(f"actuator {act.name!r} must have a ctrlrange")
        site = int(act.trnid[0])
        rot_site = rot_body.T @ data.site_xmat[site].reshape(3, 3)
        force = rot_site @ act.gear[:3]
        torque = rot_site @ act.gear[3:]
        gain = float(np.linalg.norm(force))
        if gain <= 0.0:
            raise ValueError(f"actuator {act.name!r} has no force gear")
        axis = force / gain
        positions.append(rot_body.T @ (data.site_xpos[site] - com_world))
        axes.append(axis)
        yaw.append(float(torque @ axis) / gain)
        gains.append(gain)
        lo.append(float(act.ctrlrange[0]) * gain)
        hi.append(float(act.ctrlrange[1]) * gain)
    return VehicleParams(
        mass=float(model.body_subtreemass[root]),
        inertia=rot_body.T @ inertia_world @ rot_body,
        gravity=model.opt.gravity.copy(),
        rotor_positions=np.array(positions),
        rotor_axes=np.array(axes),
        yaw_coefficients=np.array(yaw),
        thrust_min=np.array(lo),
        thrust_max=np.array(hi),
        thrust_per_ctrl=np.array(gains),
        com=rot_body.T @ (com_world - data.xpos[root]),
    )


def with_faults(model: mujoco.MjModel, disturbances: Disturbances) -> mujoco.MjModel:
    """The model of the vehicle the physics flies: ``model`` with the faults built in.

    Without an active fault this is ``model`` itself. Otherwise it is a copy, in which a
    weakened motor's gear is scaled by its ``thrust_scale``, every body of the UAV has
    ``1 + payload_mass_error`` times its mass and inertia, and the derived constants
    (subtree masses) are recomputed; ``model`` is left as it was.

    Raises:
        ConfigError: When a fault names a motor the vehicle does not have.

    """
    if not disturbances.faults_active:
        return model
    faulty = copy.deepcopy(model)
    motors = constants.UAV_MOTORS
    for fault in disturbances.motor_faults:
        if fault.motor >= len(motors):
            raise ConfigError(
                f"disturbances.motor_faults: motor {fault.motor} does not exist "
                f"(the vehicle has motors 0..{len(motors) - 1})"
            )
        act = faulty.actuator(uav_name(motors[fault.motor])).id
        faulty.actuator_gear[act, :] *= fault.thrust_scale
    factor = 1.0 + disturbances.payload_mass_error
    if factor != 1.0:
        root = faulty.body(uav_name(constants.UAV_BODY)).id
        for body in subtree_bodies(faulty, root):
            faulty.body_mass[body] *= factor
            faulty.body_inertia[body] *= factor
        mujoco.mj_setConst(faulty, mujoco.MjData(faulty))
    return faulty


def with_motor_lag(spec: mujoco.MjSpec, time_constant: float) -> mujoco.MjSpec:
    """Give every motor of the UAV in ``spec`` a first-order thrust lag (module docstring).

    Args:
        spec: A world's spec (:func:`apfsa_mj.sim.world.build_spec`), not yet compiled;
            edited in place.
        time_constant: The lag ``tau`` [s]; 0 leaves the motors as they are (the
            thrust follows the command at once).

    Returns:
        ``spec``.

    Raises:
        ConfigError: For a negative or non-finite time constant.
    """
    if not (time_constant >= 0.0 and np.isfinite(time_constant)):
        raise ConfigError(f"motor_lag: {time_constant} must be a finite number >= 0 s")
    if time_constant == 0.0:
        return spec
    for motor in constants.UAV_MOTORS:
        actuator = spec.actuator(uav_name(motor))
        actuator.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        prm = np.zeros(len(actuator.dynprm))
        prm[0] = time_constant
        actuator.dynprm = prm
    return spec
