"""The rate controller the core runs, built from the parameters.

MRAC with the modification ARC_MOD selects (sec. 4.4.2), wrapped in composite adaptation
(sec. 5.3.5) when ARC_CTRL = 2, and the torque bound of eq. 5.51 for its gains.  Rebuilt when one
of their parameters changes; the MRAC (and its estimate) is kept across rebuilds.
"""

from __future__ import annotations

import math

from onboard.control.composite import CompositeMRAC
from onboard.control.modifications import make_modification
from onboard.estimation.angular_accel import AngularAccelerationKF
from onboard.estimation.torque_bound import TorqueBound, TorqueCapacity

GYRO_NOISE = 0.005  # rad/s, the gyro noise the angular-acceleration filter assumes (its R)


def torque_authority(allocator) -> tuple:
    """(L, M, N) Nm: the torque the airframe delivers about each axis alone at half its maximum
    collective thrust (TorqueCapacity.per_axis), a property of the geometry, kn and the speed
    limits only (no mass, no inertia)."""
    return TorqueCapacity.from_allocator(allocator).per_axis(0.5 * allocator.max_thrust)


def rate_gain(k_param: float, k_time: float, authority) -> list:
    """K per axis (Nm/(rad/s)): ``k_param`` when >= 0 (ARC_K, explicit), else automatic,
    K_i = k_time * authority_i: a rate error of 1/k_time rad/s asks for the axis's whole torque
    authority, so K_i / J_i = k_time * (authority_i / J_i) follows the vehicle's angular
    acceleration authority, not its size (docs/adaptation.md sec. 7).  Yaw takes the geometric
    mean of its own authority and roll's and pitch's: reaction torque alone gives it 5-10x less
    authority per inertia, and K_z = t_K N_max left the yaw loop too slow to track the manoeuvre
    (hexa: K_z / J_z = 6 rad/s, the yaw estimate burst)."""
    if k_param >= 0.0:
        return [float(k_param)] * 3
    lx, my, nz = authority
    return [k_time * lx, k_time * my, k_time * math.sqrt(nz * 0.5 * (lx + my))]


def build_rate_controller(p: dict, mrac, current, allocator):
    """(rate controller, modification, torque bound) for parameters ``p``; ``current`` is the
    controller running now (a composite law with the same ARC_KF_LAG is updated, not rebuilt)."""
    init = [p["ARC_JXX_INIT"], p["ARC_JYY_INIT"], p["ARC_JZZ_INIT"]] + [0.0] * (mrac.n_params - 3)
    modification = make_modification(int(p["ARC_MOD"]), deadzone=p["ARC_DZ"], sigma=p["ARC_SIGMA"],
                                      nominal=init, gamma=mrac.gamma, j_min=p["ARC_J_MIN"],
                                      j_max=p["ARC_J_MAX"], n_params=mrac.n_params)
    if int(p["ARC_CTRL"]) == 2:
        lag = int(p["ARC_KF_LAG"])
        if not isinstance(current, CompositeMRAC) or current.kf.lag != lag:
            # By default (ARC_KF_LAG = 0) the angular acceleration comes from the causal filter:
            # the instrumental-variable estimator is consistent without the fixed-lag smoother,
            # the regression is not 20 samples late (composite scenario: tracking ratio 0.50
            # against 0.59 with lag 20) and the smoother's backward pass (about 12 us a sample)
            # is saved.  A new lag rebuilds the composite law (its RLS starts afresh).
            # Switched on over a learnt estimate, the online estimate pulls only once its deviation
            # is within 2 % (in a hover its variance reaches the absolute gate on little information
            # and the pull dragged a learnt Jzz 7 % away); from zero the pull starts at once (the
            # composite scenario's tracking gain comes from the first 0.1 s of each axis).
            learnt = any(x != 0.0 for x in mrac.estimate[:3])
            rate_ctrl = CompositeMRAC(mrac, gamma_rls=p["ARC_GAMMA_RLS"], rls_r=2e-6,
                                      relative=0.02 if learnt else None,
                                      kf=AngularAccelerationKF(r_meas=GYRO_NOISE * GYRO_NOISE, q_accel=300.0,
                                                               lag=lag),
                                      modification=modification)
        else:
            rate_ctrl = current
            rate_ctrl.set_modification(modification)
            rate_ctrl.set_gamma_rls(p["ARC_GAMMA_RLS"])
    else:
        rate_ctrl = mrac
        mrac.modification = modification
    j_lo = max(p["ARC_J_MIN"], 1e-9)
    torque_bound = TorqueBound(mrac.k_gain, [max(g, 1e-9) for g in mrac.gamma], [j_lo] * 3,
                               [max(p["ARC_J_MAX"], 2.0 * j_lo)] * 3, mrac.n_params,
                               TorqueCapacity.from_allocator(allocator), sigma_j_inf=j_lo)
    return rate_ctrl, modification, torque_bound
