"""The cascaded PD's arithmetic compiled with numba: the same numbers, several times faster.

:meth:`CascadedPD.update_flat <controllers.cascaded_pd.CascadedPD.update_flat>` is the
hot path of every flight (100 calls per simulated second). The plain-Python
``CascadedPD._solve`` stays the reference; :func:`pd_kernel` returns a compiled twin
of its command path (steps 1-5 of :mod:`controllers.cascaded_pd` and the mixer's
thrust-first saturation) that performs the same floating-point operations in the same
order, so its motor commands are bit-for-bit those of the reference:

* IEEE arithmetic without fast-math (no reassociation, no fused multiply-adds);
* :func:`math.sqrt`, :func:`math.cos` and :func:`math.sin` are the C library's, as in
  CPython;
* :func:`math.hypot` is not (CPython computes it its own, more accurate way), so
  :func:`cpython_hypot` implements CPython's algorithm for two arguments: lossless
  scaling by a power of two, Veltkamp-Dekker splitting, compensated summation and one
  differential correction of the square root.

Before a kernel is handed out, :func:`pd_kernel` checks the compiled hypot against
:func:`math.hypot` of the running interpreter on a fixed sample; numba missing, the
check failing, or ``APFSA_MJ_JIT=0`` in the environment give None, and the controller
stays on the reference.
"""

from __future__ import annotations

import math
import os
import types
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["cpython_hypot", "pd_kernel"]

_T27 = 134217729.0  # 2**27 + 1: the Veltkamp-Dekker splitting constant


def cpython_hypot(x: float, y: float) -> float:
    """``hypot(x, y)`` computed as CPython's :func:`math.hypot` computes it (pure Python).

    Both coordinates are scaled by the power of two below the larger one, each square is
    split exactly into a high and a low part, the parts are summed with compensation
    (the sum starts at 1.0 so that it always dominates its terms), and the square root
    of the sum is corrected once by ``x / (2 h)`` with the exactly computed residual.
    """
    x = abs(x)
    y = abs(y)
    largest = 0.0
    if x > largest:
        largest = x
    if y > largest:
        largest = y
    if math.isinf(largest):
        return largest
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if largest == 0.0:
        return largest
    _, exponent = math.frexp(largest)
    if exponent < -1023:  # subnormal: divide instead of scaling
        csum, frac1 = 1.0, 0.0
        for v in (x, y):
            v = v / largest
            v = v * v
            old = csum
            csum += v
            frac1 += (old - csum) + v
        return largest * math.sqrt(csum - 1.0 + frac1)
    scale = math.ldexp(1.0, -exponent)
    csum, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0
    for v in (x, y):
        v = v * scale
        t = v * _T27
        hi = t - (t - v)
        lo = v - hi
        v2 = hi * hi
        old = csum
        csum += v2
        frac1 += (old - csum) + v2
        v2 = 2.0 * hi * lo
        old = csum
        csum += v2
        frac2 += (old - csum) + v2
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    t = h * _T27
    hi = t - (t - h)
    lo = h - hi
    v2 = -hi * hi
    old = csum
    csum += v2
    frac1 += (old - csum) + v2
    v2 = -2.0 * hi * lo
    old = csum
    csum += v2
    frac2 += (old - csum) + v2
    v2 = -lo * lo
    old = csum
    csum += v2
    frac3 += (old - csum) + v2
    v2 = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + v2 / (2.0 * h)) / scale


# Layout of the constants array the kernel reads (see CascadedPD.__init__).
K_GAINS = slice(0, 11)  # kp_xy kd_xy kp_z kd_z k_att k_rate k_att_yaw k_rate_yaw a_xy a_up a_down
K_KI, K_ZONE, K_BOUND, K_PERIOD, K_MASS, K_TAN = 11, 12, 13, 14, 15, 16
K_GRAVITY = slice(17, 20)
K_INERTIA = slice(20, 29)  # row-major 3 x 3
K_C = slice(29, 33)  # the mixer's collective column
K_RP = slice(33, 41)  # roll/pitch rows, 4 x 2 row-major
K_YAW = slice(41, 45)
K_LO = slice(45, 49)
K_HI = slice(49, 53)
K_TMIN, K_TMAX = 53, 54
K_PER_CTRL = slice(55, 59)
K_CTRL_LO = slice(59, 63)
K_CTRL_HI = slice(63, 67)
K_KI_ATT, K_KI_ATT_YAW, K_ZONE_ATT, K_BOUND_ATT, K_BOUND_ATT_YAW = 67, 68, 69, 70, 71
K_SIZE = 72

_CACHE: dict[str, Any] = {}

# The kernel's helpers, as the kernel calls them; compiled, _build binds the compiled ones.
hypot = cpython_hypot


def _largest_scale(base: Any, part: Any, lo: Any, hi: Any) -> float:
    """The mixer's largest feasible scale of ``part`` on ``base``, on arrays of 4."""
    scale = 1.0
    for i in range(4):
        p = part[i]
        if p > 0.0:
            room = (hi[i] - base[i]) / p
        elif p < 0.0:
            room = (lo[i] - base[i]) / p
        else:
            continue
        if room < scale:
            scale = room
    return max(scale, 0.0)


def _solve(  # checked against the reference by the tests
    k: Any,
    integral: float,
    ix: float, iy: float, iz: float,
    px: float, py: float, pz: float,
    qw: float, qx: float, qy: float, qz: float,
    vx: float, vy: float, vz: float,
    wx: float, wy: float, wz: float,
    rx: float, ry: float, rz: float,
    rvx: float, rvy: float, rvz: float,
    ref_yaw: float,
    has_acc: bool,
    rax: float, ray: float, raz: float,
    ref_yaw_rate: float, ref_yaw_accel: float,
) -> tuple[float, float, float, float, float, float, float, float]:
    """``CascadedPD._solve``'s command path on floats: four commands and the integrals."""
    kp_xy, kd_xy, kp_z, kd_z = k[0], k[1], k[2], k[3]
    k_att, k_rate, k_att_yaw, k_rate_yaw = k[4], k[5], k[6], k[7]
    a_xy, a_up, a_down = k[8], k[9], k[10]
    ax = -kp_xy * (px - rx) - kd_xy * (vx - rvx)
    ay = -kp_xy * (py - ry) - kd_xy * (vy - rvy)
    az = -kp_z * (pz - rz) - kd_z * (vz - rvz)
    if has_acc:
        ax += rax
        ay += ray
        az += raz
    horizontal = hypot(ax, ay)
    if horizontal > a_xy:
        shrink = a_xy / horizontal
        ax *= shrink
        ay *= shrink
    az = min(max(az, -a_down), a_up)
    ki_z = k[11]
    if ki_z > 0.0:
        e_z = rz - pz
        if abs(e_z) < k[12]:
            bound = k[13]
            bias = integral + ki_z * e_z * k[14]
            integral = min(max(bias, -bound), bound)
        az += integral
    m = k[15]
    fx = m * (ax - k[17])
    fy = m * (ay - k[18])
    fz = m * (az - k[19])
    fz = max(fz, 1e-6)
    f_horizontal = hypot(fx, fy)
    f_horizontal_max = fz * k[16]
    if f_horizontal > f_horizontal_max:
        shrink = f_horizontal_max / f_horizontal
        fx *= shrink
        fy *= shrink
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    b3x, b3y, b3z = fx / f_norm, fy / f_norm, fz / f_norm
    c1x, c1y = math.cos(ref_yaw), math.sin(ref_yaw)
    b2x = -b3z * c1y
    b2y = b3z * c1x
    b2z = b3x * c1y - b3y * c1x
    n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
    b1x = b2y * b3z - b2z * b3y
    b1y = b2z * b3x - b2x * b3z
    b1z = b2x * b3y - b2y * b3x
    collective = fx * r02 + fy * r12 + fz * r22
    m01 = b1x * r01 + b1y * r11 + b1z * r21
    m02 = b1x * r02 + b1y * r12 + b1z * r22
    m10 = b2x * r00 + b2y * r10 + b2z * r20
    m12 = b2x * r02 + b2y * r12 + b2z * r22
    m20 = b3x * r00 + b3y * r10 + b3z * r20
    m21 = b3x * r01 + b3y * r11 + b3z * r21
    erx = 0.5 * (m21 - m12)
    ery = 0.5 * (m02 - m20)
    erz = 0.5 * (m10 - m01)
    alx = -k_att * erx - k_rate * (wx - ref_yaw_rate * r20) + ref_yaw_accel * r20
    aly = -k_att * ery - k_rate * (wy - ref_yaw_rate * r21) + ref_yaw_accel * r21
    alz = -k_att_yaw * erz - k_rate_yaw * (wz - ref_yaw_rate * r22) + ref_yaw_accel * r22
    if erx * erx + ery * ery + erz * erz < k[69] * k[69]:
        step = k[67] * k[14]
        bound = k[70]
        ix = min(max(ix - step * erx, -bound), bound)
        iy = min(max(iy - step * ery, -bound), bound)
        bound = k[71]
        iz = min(max(iz - k[68] * k[14] * erz, -bound), bound)
    alx += ix
    aly += iy
    alz += iz
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = (
        k[20], k[21], k[22], k[23], k[24], k[25], k[26], k[27], k[28]
    )
    jwx = j00 * wx + j01 * wy + j02 * wz
    jwy = j10 * wx + j11 * wy + j12 * wz
    jwz = j20 * wx + j21 * wy + j22 * wz
    tx = j00 * alx + j01 * aly + j02 * alz + (wy * jwz - wz * jwy)
    ty = j10 * alx + j11 * aly + j12 * alz + (wz * jwx - wx * jwz)
    tz = j20 * alx + j21 * aly + j22 * alz + (wx * jwy - wy * jwx)
    # --- the mixer, thrust first ---
    t = min(max(collective, k[53]), k[54])
    base = np.empty(4)
    rp = np.empty(4)
    yaw = np.empty(4)
    for i in range(4):
        base[i] = t * k[29 + i]
        rp[i] = k[33 + 2 * i] * tx + k[34 + 2 * i] * ty
    lo = k[45:49]
    hi = k[49:53]
    s_rp = _largest_scale(base, rp, lo, hi)
    for i in range(4):
        base[i] = base[i] + s_rp * rp[i]
        yaw[i] = k[41 + i] * tz
    s_yaw = _largest_scale(base, yaw, lo, hi)
    ctrl = np.empty(4)
    for i in range(4):
        thrust = min(max(base[i] + s_yaw * yaw[i], lo[i]), hi[i])
        ctrl[i] = min(max(thrust / k[55 + i], k[59 + i]), k[63 + i])
    return ctrl[0], ctrl[1], ctrl[2], ctrl[3], integral, ix, iy, iz



def _rebound(fn: Callable[..., Any], helpers: dict[str, Any]) -> Callable[..., Any]:
    """``fn`` with the global names in ``helpers`` bound to other functions."""
    return types.FunctionType(fn.__code__, {**fn.__globals__, **helpers}, fn.__name__)


def _build() -> Callable[..., tuple[float, ...]] | None:
    try:
        import numba
    except ImportError:
        return None
    # Module-level functions compiled with their helpers bound to the compiled forms:
    # no closure, so numba's on-disk cache finds them again in the next process (a
    # kernel closing over other compiled functions is compiled anew in every process).
    jit = numba.njit(cache=True)
    hypot = jit(cpython_hypot)
    solve = jit(_rebound(_solve, {"hypot": hypot, "_largest_scale": jit(_largest_scale)}))

    # The compiled hypot must be CPython's here and now, or the kernel is not used.
    rng = np.random.default_rng(12)
    sample = rng.normal(size=(4000, 2)) * rng.choice([1e-3, 1.0, 30.0, 1e4], size=(4000, 1))
    for x, y in sample.tolist():
        if hypot(x, y) != math.hypot(x, y):
            return None
    for x, y in ((0.0, 0.0), (3.0, 4.0), (1e-310, 2e-310), (-5.0, 0.0)):
        if hypot(x, y) != math.hypot(x, y):
            return None
    result: Callable[..., tuple[float, ...]] = solve
    return result


def pd_kernel() -> Callable[..., tuple[float, ...]] | None:
    """The compiled command path of the cascaded PD, or None (see the module docstring).

    Built (or loaded from numba's on-disk cache) on first use, then kept.
    """
    if os.environ.get("APFSA_MJ_JIT", "1") == "0":
        return None
    if "kernel" not in _CACHE:
        _CACHE["kernel"] = _build()
    kernel: Callable[..., tuple[float, ...]] | None = _CACHE["kernel"]
    return kernel
