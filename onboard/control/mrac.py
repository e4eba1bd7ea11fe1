"""Model reference adaptive control of the body rates with online inertia estimation (thesis ch. 5).

Plant (eq. 5.1): J w_dot + w x J w = tau.  With the parameter vector J_bar and the transformation
T(w) (eq. 5.3/5.4 for the full tensor, eq. 5.23/5.24 for the diagonal), w x J w = w^x T(w) J_bar
and J a = T(a) J_bar (eq. 5.12), so the rate error obeys

    J e_dot = tau - F J_bar,          F = w^x T(w) + T(w_ref_dot)           (eq. 5.18, 5.19)

and the control and adaptation laws

    tau     = -K e + F J_hat                                                 (eq. 5.21)
    J_hat'  = -Gamma F^T e                                                   (eq. 5.20)

make V = 1/2 (e^T J e + J_tilde^T Gamma^-1 J_tilde) (eq. 5.30) non-increasing, V' = -e^T K e (eq. 5.36).
Note: eq. 5.19 is written with (w_tilde + w_des), i.e. the measured rate w, and the text's eq. 5.9
defines the error against w_des; the block diagrams (fig. 5.2) feed the reference model's output
w_ref into the error, which is what we do (w_des -> reference model -> w_ref, w_ref_dot).

Actuator lag (thesis sec. 5.3.2, "pseudo-hedge").  The motors deliver the commanded torque through
a first-order lag G(s) = 1/(tau_m s + 1) (sec. 3.4).  Fed straight into eq. 5.20 the lag biases the
estimate (docs/architecture.md sec. 6: about 15 % low for a 0.2 s reference model).  We account for it
the way pseudo-control hedging does: the reference the vehicle is asked to follow is the reference
model's output passed through the actuator model, w_m = G w_ref, and the regressor that drives the
adaptation is passed through the same model, F_f = G F.  With tau = -K e + F J_hat and a slowly
varying J_hat the actuator delivers G tau ~ -K G e + F_f J_hat, so with e = w - w_m

    J e_dot = -K G e + F_f J_tilde + (G[w^x T(w)] - w^x T(w)) J_bar

which is eq. 5.28 with F replaced by F_f, plus a residual that is quadratic in the rates and small
for the rates a multirotor flies; the law J_hat' = -Gamma F_f^T e is then unbiased.  With
tau_m = 0 the filter is the identity and the laws are exactly eq. 5.20/5.21.

Discrete time (docs/architecture.md sec. 6): the law runs at a fixed step dt.  The adaptation is
integrated with forward Euler, stable while roughly Gamma |F|^2 / K dt < 2; the reference model and
the actuator model are integrated exactly.

Normalised gradient (docs/adaptation.md).  Frozen at a regressor F, the error loop with the lag is
J tau s^3 + J s^2 + K s + Gamma |F|^2 = 0 per axis, stable iff Gamma |F|^2 < K / tau (Routh; J
cancels), and without lag damped by zeta = K / (2 sqrt(Gamma |F|^2 J)).  The plain law leaves
Gamma |F|^2 to the user and the manoeuvre: in flight (tau = 0.05 s, K = 1) Gamma = 1.3 already sits
at the limit.  With ``norm_margin`` c > 0 the step is divided by

    m^2 = 1 + sum_c Gamma_c |F_f,c|^2 / kappa,   kappa = min(c K_min / (tau_m + dt), K_min^2 / J_up)

(F_f,c the c-th column of the filtered regressor, J_up = 2 max_i J_hat_ii, the damping term left
out while the estimate is not positive), so Gamma_eff |F|^2 < kappa for every Gamma: a larger
Gamma learns faster where the excitation is weak and never pushes the loop past c times its limit.
Each column counts as at least REGRESSOR_FLOOR (Gamma_eff <= kappa / (n phi_0^2)), and Gamma is
read per unit of K (Gamma_c K_c / K_REF): both the slow pole Gamma |F|^2 / K and the limit scale
with K.  c = 0 is the thesis's plain law, Gamma as given.

Rate damping and torque bias (``damping`` True; docs/adaptation.md sec. 6).  Rotors damp the body
rates (inflow change on the descending side, rotor drag, flapping: sim/aero.py), a torque that
eq. 5.1 does not have, and a CoM off the rotors' centre or mismatched motors leave a constant
torque.  The model is then

    J w_dot + w x J w + D w + b = tau,        D = diag(D_x, D_y, D_z) >= 0 (Nm s/rad), b (Nm),

linear in (J_bar, D, b), so the regressor gains six columns: D_i's is a rate in row i, b_i's is 1
in row i.  Which rate: the law is tau = -K e + F J_hat + D_hat w_ref + b_hat with the reference
rate w_ref, not the measured w.  Through the motors the damping term arrives as D_hat G w_ref =
D_hat w_m, and with w = w_m + e the plant's damping is D w_m + D e, so

    J e_dot = -K G e + F_f J_tilde + D_tilde w_m + b_tilde - D e        (pseudo-hedge as above)

and -D e only adds damping to the error loop.  With D_hat w (measured) instead, the lag leaves
D_hat (G w - w) ~ -D tau_m w_dot, which the law reads as inertia: J + D tau_m (measured on a
known plant, tests/test_onboard_damping.py: +6 % for D tau_m / J = 6 %).  The adaptation is
D_hat_i' = -Gamma_D,i (G w_ref,i) e_i, b_hat_i' = -Gamma_b,i (G 1) e_i: the same pseudo-hedge
filter as F (G w_ref = w_m; G 1 the filter's step response, 1 once settled), a noise-free
regressor.  V = 1/2 (e^T J e + sum theta_tilde^2 / Gamma) is again non-increasing.
Gamma for the new columns, from axis i's Gamma_J,ii (the slow pole Gamma |phi|^2 / K is 1/s for
every column, so Gamma_D = Gamma_J / T^2 and Gamma_b = Gamma_J / T^4 for a time scale T):
DAMP_GAMMA = 1 1/s^2 and BIAS_GAMMA = 0.1 1/s^4 times Gamma_J,ii (T = 1 s and 1.8 s; per unit of
K when normalised, as the inertia columns).  They enter m^2 like the inertia columns (no floor: the inertia columns'
floors already bound the step as Gamma grows).  Projection onto the box 0 <= D_i <= D_max,i,
|b_i| <= b_max,i (``set_damping_bounds``): with a diagonal Gamma the projection onto a box is the
clamp, which never moves the estimate away from a true parameter inside it.  ``modification``
acts on the inertia only; D and b have only their box.  With ``damping`` False the law is exactly
the one above (the same operations), D = b = 0.

Pure: plain floats in the per-step method, no clock, no I/O.  Modifications of the adaptation law
(dead-zone, sigma, e-modification, projection: thesis sec. 4.4.2) plug in through ``modification``.
"""

from __future__ import annotations

import math

from onboard.control.reference_model import FirstOrderReference

# phi_0 (rad/s^2): the normaliser counts every parameter's regressor as at least this large, so
# Gamma_eff <= kappa / phi_0^2 however large Gamma: where the reference carries less excitation
# than phi_0 the tracking error is mostly noise and unmodelled dynamics, not information.
REGRESSOR_FLOOR = 1.0
# The normalised law reads Gamma per unit of K (Nm/(rad/s)): at K = K_REF it is the thesis's Gamma.
K_REF = 1.0
# Gamma of the damping and bias columns relative to axis i's inertia column (1/s^2 and 1/s^4: the
# time scale T of the module docstring, 1 s for D, 1.8 s for b).  The bias column's regressor is 1
# at every sample, so its Gamma adds to m^2 all the time: at 1 it doubled the inertia columns'
# floor and slowed J (short in-flight manoeuvre: Jzz -2.2 % against -1.2 % at 0.1).
DAMP_GAMMA = 1.0
BIAS_GAMMA = 0.1


class RateMRAC:
    """MRAC rate controller; ``update`` returns the body torque command (Nm, body FRD).

    ``n_params`` is 3 (diagonal inertia, eq. 5.23) or 6 (full tensor, eq. 5.3: Jxx, Jyy, Jzz, Jyz,
    Jxz, Jxy).  Gains ``k_gain`` (Nm/(rad/s)) and ``gamma`` are per axis / per parameter.
    """

    def __init__(
        self,
        k_gain=(1.0, 1.0, 1.0),
        gamma=(1.0, 1.0, 1.0),
        ref_tau: float = 0.1,
        actuator_tau: float = 0.05,
        inertia0=None,
        n_params: int = 3,
        norm_margin: float = 0.0,
        damping: bool = False,
    ) -> None:
        if n_params not in (3, 6):
            raise ValueError(f"n_params must be 3 or 6, got {n_params}")
        self.n_params = n_params
        self.reference = FirstOrderReference(ref_tau)
        self.set_gains(k_gain, gamma)
        self.actuator_tau = float(actuator_tau)
        self._act_dt = -1.0
        self._act_alpha = 1.0
        self.set_norm_margin(norm_margin)
        self.norm_scale = 1.0  # 1 / m^2 of the last adapting step
        self.estimate = [0.0] * n_params
        self.damping = [0.0, 0.0, 0.0]      # D_hat (Nm s/rad) per body axis
        self.bias = [0.0, 0.0, 0.0]         # b_hat (Nm) per body axis
        self.damping_max = [math.inf] * 3   # the box of the projection: 0 <= D <= damping_max
        self.bias_max = [math.inf] * 3      # |b| <= bias_max
        self.set_damping(damping)
        if inertia0 is not None:
            self.set_estimate(inertia0)
        self.held = (False, False, False)  # axes whose J, D, b an outside estimator sets (no gradient step)
        self.modification = None  # callable(estimate, step, ex, ey, ez, dt) -> new estimate, see onboard/control/modifications.py
        self.reset_tracking()

    # ----------------------------------------------------------------- settings
    def set_gains(self, k_gain, gamma) -> None:
        k = _triple(k_gain, "k_gain")
        g = list(gamma) if hasattr(gamma, "__len__") else [float(gamma)] * self.n_params
        if len(g) == 3 and self.n_params == 6:
            g = g + g
        if len(g) != self.n_params:
            raise ValueError(f"gamma needs {self.n_params} entries, got {len(g)}")
        for value in k + g:
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"gains must be finite and >= 0, got {value}")
        self.k_gain = k
        self.gamma = [float(x) for x in g]
        self._act_dt = -1.0  # recompute kappa and the gains the law uses

    def set_held(self, held) -> None:
        """Axes (3 bools) whose diagonal inertia, damping and bias the law no longer adapts: an
        outside estimator sets them (``set_estimate``, ``set_damping_estimate``).  The diagonal
        model only; the other axes adapt as before."""
        held = tuple(bool(h) for h in held)
        if len(held) != 3:
            raise ValueError(f"held needs 3 flags, got {held}")
        if any(held) and self.n_params != 3:
            raise ValueError("held axes need the diagonal model (3 parameters)")
        self.held = held

    def set_norm_margin(self, margin: float) -> None:
        """Fraction c of the adaptation loop's stability limit the normalised law may use; 0: plain law."""
        if not (math.isfinite(margin) and 0.0 <= margin <= 1.0):
            raise ValueError(f"normalisation margin must be within 0..1, got {margin}")
        self.norm_margin = float(margin)
        self._act_dt = -1.0

    def set_damping(self, enabled: bool) -> None:
        """Learn and use the rate damping D and torque bias b (module docstring); off: D = b = 0."""
        self.damp_enabled = bool(enabled)
        if not self.damp_enabled:
            self.damping = [0.0, 0.0, 0.0]
            self.bias = [0.0, 0.0, 0.0]
        self._act_dt = -1.0

    def set_damping_bounds(self, damping_max, bias_max) -> None:
        """The projection's box per axis: 0 <= D_i <= damping_max_i (Nm s/rad), |b_i| <= bias_max_i (Nm)."""
        dm, bm = _triple(damping_max, "damping_max"), _triple(bias_max, "bias_max")
        for value in dm + bm:
            if not value >= 0.0:
                raise ValueError(f"damping and bias bounds must be >= 0, got {value}")
        self.damping_max, self.bias_max = dm, bm
        self.set_damping_estimate(self.damping, self.bias)

    def set_damping_estimate(self, damping, bias) -> None:
        """Set D_hat and b_hat (3 finite values each), clamped into the projection's box."""
        d, b = _triple(damping, "damping"), _triple(bias, "bias")
        if not all(math.isfinite(v) for v in d + b):
            raise ValueError(f"damping and bias need finite values, got {d}, {b}")
        dm, bm = self.damping_max, self.bias_max
        self.damping = [min(max(d[i], 0.0), dm[i]) for i in range(3)]
        self.bias = [min(max(b[i], -bm[i]), bm[i]) for i in range(3)]

    def _discretise(self, dt: float) -> None:
        """Coefficients that depend on dt, tau_m and K only: the actuator model's pole and kappa's terms."""
        self._act_dt = dt
        tau = self.actuator_tau
        self._act_alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
        k_min = min(self.k_gain)
        self._kappa_lag = self.norm_margin * k_min / (tau + dt)
        self._kappa_damp = 0.5 * k_min * k_min  # / max J_hat_ii: K^2 / J_up with J_up = 2 max J_hat_ii
        g = self.gamma
        if self.norm_margin > 0.0:
            # Gamma per unit of K: the slow pole Gamma |F|^2 / K and the limit c K / tau both scale
            # with K, so a change of K keeps the learning speed and the margin.
            k = self.k_gain
            g = [g[c] * (k[c] if c < 3 else k_min) / K_REF for c in range(self.n_params)]
        self._gamma_law = g
        # m^2 weighs column c by K_min / K_c: kappa is the limit of the axis with the smallest K,
        # and column c's own limit is K_c / K_min times larger (c K_c / tau), so with K per axis
        # (ARC_K < 0: K follows each axis's torque authority) a weak yaw gain does not throttle
        # roll and pitch.  With equal K the weights are exactly 1: the law as before.
        wn = [1.0 if k[c] <= 0.0 else k_min / k[c] for c in range(3)] if self.norm_margin > 0.0 else [1.0] * 3
        gn = [g[c] * (wn[c] if c < 3 else 1.0) for c in range(self.n_params)]
        self._gamma_norm = gn
        self._gamma_floor = REGRESSOR_FLOOR * REGRESSOR_FLOOR * sum(gn)
        # the damping and bias columns' Gamma from axis i's inertia column (already per unit of K)
        self._damp = self.damp_enabled
        self._gamma_damp = [DAMP_GAMMA * g[i] for i in range(3)]
        self._gamma_bias = [BIAS_GAMMA * g[i] for i in range(3)]
        self._norm_damp = [x * wn[i] for i, x in enumerate(self._gamma_damp)]
        self._norm_bias = [x * wn[i] for i, x in enumerate(self._gamma_bias)]
        # -Gamma dt of the six columns, the per-step factors of their Euler step
        self._damp_step = tuple(-x * dt for x in self._gamma_damp + self._gamma_bias)

    def rate_bound(self, estimate=None) -> float:
        """kappa (1/s^2 times kg m^2 ... in Nm/(rad/s)/s): the bound on Gamma_eff |F|^2, inf if not normalised."""
        if self.norm_margin <= 0.0 or self._act_dt <= 0.0:
            return math.inf
        j = self.estimate if estimate is None else estimate
        kap = self._kappa_lag
        jm = max(j[0], j[1], j[2])
        if jm > 0.0 and self._kappa_damp / jm < kap:
            kap = self._kappa_damp / jm
        return kap

    def set_estimate(self, values) -> None:
        values = [float(v) for v in values]
        if len(values) == 3 and self.n_params == 6:
            values = values + [0.0, 0.0, 0.0]
        if len(values) != self.n_params or not all(math.isfinite(v) for v in values):
            raise ValueError(f"inertia estimate needs {self.n_params} finite values, got {values}")
        self.estimate = values

    def set_actuator_tau(self, tau: float) -> None:
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"actuator time constant must be >= 0 s, got {tau}")
        self.actuator_tau = float(tau)
        self._act_dt = -1.0

    def reset_tracking(self) -> None:
        """Forget the reference and filter states (not the estimate): on arming, after landing."""
        self.reference.reset()
        self.ref_rate = [0.0, 0.0, 0.0]     # w_ref at the current sample
        self.model_rate = [0.0, 0.0, 0.0]   # w_m = G w_ref, what the vehicle is asked to follow
        self.error = [0.0, 0.0, 0.0]        # e = w - w_m
        self.torque = [0.0, 0.0, 0.0]
        self._f_filtered = [0.0] * (3 * self.n_params)
        self._w_filtered = [0.0, 0.0, 0.0, 0.0]  # G w_ref (the damping columns) and G 1 (the bias columns)

    # ----------------------------------------------------------------- the law
    def update(self, des_x, des_y, des_z, p, q, r, dt, adapt=True):
        """One control step: desired and measured body rates (rad/s), step dt (s).

        Returns (L, M, N) in Nm.  ``adapt`` False freezes the estimate (thrust gate, sec. 5.4).
        """
        ref = self.reference
        wrx, wry, wrz = ref.rate_x, ref.rate_y, ref.rate_z
        ref.step(des_x, des_y, des_z, dt)
        ax, ay, az = ref.accel_x, ref.accel_y, ref.accel_z
        rr = self.ref_rate
        rr[0], rr[1], rr[2] = wrx, wry, wrz
        if self.n_params != 3:
            return self._update_general(wrx, wry, wrz, ax, ay, az, p, q, r, dt, adapt)

        # The diagonal law (eq. 5.23/5.24) with the loops written out: the same operations in the
        # same order as the general code (_update_general; the hot path, 2.5x faster).
        # F (eq. 5.19) row-major: (ax, -r q, q r | r p, ay, -p r | -q p, p q, az)
        f1 = -r * q
        f2 = q * r
        f3 = r * p
        f5 = -p * r
        f6 = -q * p
        f7 = p * q
        if dt != self._act_dt:
            self._discretise(dt)
        beta = self._act_alpha
        wm = self.model_rate
        if beta >= 1.0:
            wm[0], wm[1], wm[2] = wrx, wry, wrz
            g0, g1, g2, g3, g4, g5, g6, g7, g8 = ax, f1, f2, f3, ay, f5, f6, f7, az
        else:
            ff = self._f_filtered
            g0 = ff[0] = ff[0] + (ax - ff[0]) * beta
            g1 = ff[1] = ff[1] + (f1 - ff[1]) * beta
            g2 = ff[2] = ff[2] + (f2 - ff[2]) * beta
            g3 = ff[3] = ff[3] + (f3 - ff[3]) * beta
            g4 = ff[4] = ff[4] + (ay - ff[4]) * beta
            g5 = ff[5] = ff[5] + (f5 - ff[5]) * beta
            g6 = ff[6] = ff[6] + (f6 - ff[6]) * beta
            g7 = ff[7] = ff[7] + (f7 - ff[7]) * beta
            g8 = ff[8] = ff[8] + (az - ff[8]) * beta
        ex = p - wm[0]
        ey = q - wm[1]
        ez = r - wm[2]
        err = self.error
        err[0], err[1], err[2] = ex, ey, ez

        # Control law eq. 5.21 with the unfiltered F.
        j = self.estimate
        j0, j1, j2 = j[0], j[1], j[2]
        k = self.k_gain
        tx = -k[0] * ex + ax * j0 + f1 * j1 + f2 * j2
        ty = -k[1] * ey + f3 * j0 + ay * j1 + f5 * j2
        tz = -k[2] * ez + f6 * j0 + f7 * j1 + az * j2
        damp = self._damp
        if damp:
            # the damping and bias columns: D_hat w_ref + b_hat, filtered regressor G w_ref, G 1
            d, b, wf = self.damping, self.bias, self._w_filtered
            tx = tx + d[0] * wrx + b[0]
            ty = ty + d[1] * wry + b[1]
            tz = tz + d[2] * wrz + b[2]
            if beta >= 1.0:
                h0, h1, h2, h3 = wrx, wry, wrz, 1.0
            else:
                h0 = wf[0] = wf[0] + (wrx - wf[0]) * beta
                h1 = wf[1] = wf[1] + (wry - wf[1]) * beta
                h2 = wf[2] = wf[2] + (wrz - wf[2]) * beta
                h3 = wf[3] = wf[3] + (1.0 - wf[3]) * beta
        tau = self.torque
        tau[0], tau[1], tau[2] = tx, ty, tz

        # Adaptation law eq. 5.20 on the filtered regressor, forward Euler.
        if adapt:
            g = self._gamma_law
            s0 = -g[0] * (g0 * ex + g3 * ey + g6 * ez) * dt
            s1 = -g[1] * (g1 * ex + g4 * ey + g7 * ez) * dt
            s2 = -g[2] * (g2 * ex + g5 * ey + g8 * ez) * dt
            if damp:
                c0, c1, c2, c3, c4, c5 = self._damp_step
                u0 = c0 * h0 * ex
                u1 = c1 * h1 * ey
                u2 = c2 * h2 * ez
                v0 = c3 * h3 * ex
                v1 = c4 * h3 * ey
                v2 = c5 * h3 * ez
            kap = self._kappa_lag
            if kap > 0.0:
                # Normalised gradient: Gamma_eff |F_f|^2 < kappa (module docstring).
                jm = j0 if j0 > j1 else j1
                if j2 > jm:
                    jm = j2
                if jm > 0.0 and self._kappa_damp < kap * jm:
                    kap = self._kappa_damp / jm
                gn = self._gamma_norm
                n2 = (gn[0] * (g0 * g0 + g3 * g3 + g6 * g6) + gn[1] * (g1 * g1 + g4 * g4 + g7 * g7)
                      + gn[2] * (g2 * g2 + g5 * g5 + g8 * g8) + self._gamma_floor)
                if damp:
                    gd, gb = self._norm_damp, self._norm_bias
                    n2 = n2 + (gd[0] * h0 * h0 + gd[1] * h1 * h1 + gd[2] * h2 * h2
                               + (gb[0] + gb[1] + gb[2]) * h3 * h3)
                m = kap / (kap + n2)
                self.norm_scale = m
                s0 *= m
                s1 *= m
                s2 *= m
                if damp:
                    u0 *= m
                    u1 *= m
                    u2 *= m
                    v0 *= m
                    v1 *= m
                    v2 *= m
            held = self.held
            if held[0] or held[1] or held[2]:
                # an outside estimator owns these axes (set_held): no gradient step on them
                if held[0]:
                    s0 = 0.0
                    if damp:
                        u0 = v0 = 0.0
                if held[1]:
                    s1 = 0.0
                    if damp:
                        u1 = v1 = 0.0
                if held[2]:
                    s2 = 0.0
                    if damp:
                        u2 = v2 = 0.0
            if damp:
                # projection onto the box 0 <= D <= D_max, |b| <= b_max: the clamp (diagonal Gamma)
                dm, bm = self.damping_max, self.bias_max
                x = d[0] + u0
                d[0] = 0.0 if x < 0.0 else dm[0] if x > dm[0] else x
                x = d[1] + u1
                d[1] = 0.0 if x < 0.0 else dm[1] if x > dm[1] else x
                x = d[2] + u2
                d[2] = 0.0 if x < 0.0 else dm[2] if x > dm[2] else x
                x = b[0] + v0
                b[0] = -bm[0] if x < -bm[0] else bm[0] if x > bm[0] else x
                x = b[1] + v1
                b[1] = -bm[1] if x < -bm[1] else bm[1] if x > bm[1] else x
                x = b[2] + v2
                b[2] = -bm[2] if x < -bm[2] else bm[2] if x > bm[2] else x
            if self.modification is None:
                j[0] = j0 + s0
                j[1] = j1 + s1
                j[2] = j2 + s2
            else:
                new = self.modification(j, [s0, s1, s2], ex, ey, ez, dt)
                if held[0] or held[1] or held[2]:   # (leakage and projection leave held axes alone)
                    new = [j0 if held[0] else new[0], j1 if held[1] else new[1], j2 if held[2] else new[2]]
                self.estimate = new

        # Advance the actuator-model reference to the next sample, exactly (see _update_general).
        if beta < 1.0:
            lead = dt - self.actuator_tau * beta
            wm[0] += (wrx - wm[0]) * beta + ax * lead
            wm[1] += (wry - wm[1]) * beta + ay * lead
            wm[2] += (wrz - wm[2]) * beta + az * lead
        return tx, ty, tz

    def _update_general(self, wrx, wry, wrz, ax, ay, az, p, q, r, dt, adapt):
        """``update`` for any number of parameters (the full tensor, eq. 5.3), with loops."""
        # F (eq. 5.19), built row-major from the measured rate and the reference acceleration.
        if self.n_params == 3:
            f = (ax, -r * q, q * r,
                 r * p, ay, -p * r,
                 -q * p, p * q, az)
        else:
            f = (ax, -r * q, q * r, q * q - r * r, q * p + az, -r * p + ay,
                 r * p, ay, -p * r, -p * q + az, r * r - p * p, r * q + ax,
                 -q * p, p * q, az, p * r + ay, -q * r + ax, p * p - q * q)

        # Actuator model G: w_m = G w_ref and F_f = G F (exact discretisation; identity if tau_m = 0).
        if dt != self._act_dt:
            self._discretise(dt)
        beta = self._act_alpha
        wm = self.model_rate
        if beta >= 1.0:
            wm[0], wm[1], wm[2] = wrx, wry, wrz
            ff = list(f)
        else:
            ff = self._f_filtered
            for i in range(len(ff)):
                ff[i] += (f[i] - ff[i]) * beta
        ex = p - wm[0]
        ey = q - wm[1]
        ez = r - wm[2]
        self.error[0], self.error[1], self.error[2] = ex, ey, ez

        # Control law eq. 5.21 with the unfiltered F: the actuator applies the lag itself.
        j = self.estimate
        k = self.k_gain
        n = self.n_params
        tx = -k[0] * ex
        ty = -k[1] * ey
        tz = -k[2] * ez
        for c in range(n):
            jc = j[c]
            tx += f[c] * jc
            ty += f[n + c] * jc
            tz += f[2 * n + c] * jc
        damp = self._damp
        if damp:
            # the damping and bias columns (module docstring): D_hat w_ref + b_hat, regressor G w_ref, G 1
            d, b, wf = self.damping, self.bias, self._w_filtered
            w = (wrx, wry, wrz)
            tx = tx + d[0] * wrx + b[0]
            ty = ty + d[1] * wry + b[1]
            tz = tz + d[2] * wrz + b[2]
            if beta >= 1.0:
                h = [wrx, wry, wrz, 1.0]
            else:
                for i in range(3):
                    wf[i] += (w[i] - wf[i]) * beta
                wf[3] += (1.0 - wf[3]) * beta
                h = wf
        self.torque[0], self.torque[1], self.torque[2] = tx, ty, tz

        # Adaptation law eq. 5.20 on the filtered regressor, forward Euler.
        if adapt:
            g = self._gamma_law
            step = [
                -g[c] * (ff[c] * ex + ff[n + c] * ey + ff[2 * n + c] * ez) * dt
                for c in range(n)
            ]
            if damp:
                e = (ex, ey, ez)
                gd, gb, cs = self._gamma_damp, self._gamma_bias, self._damp_step
                d_step = [cs[i] * h[i] * e[i] for i in range(3)]
                b_step = [cs[3 + i] * h[3] * e[i] for i in range(3)]
            if self._kappa_lag > 0.0:
                kap = self.rate_bound(j)
                gn, nd, nb = self._gamma_norm, self._norm_damp, self._norm_bias
                n2 = self._gamma_floor + sum(
                    gn[c] * (ff[c] * ff[c] + ff[n + c] * ff[n + c] + ff[2 * n + c] * ff[2 * n + c]) for c in range(n))
                if damp:
                    n2 += sum(nd[i] * h[i] * h[i] + nb[i] * h[3] * h[3] for i in range(3))
                m = kap / (kap + n2)
                self.norm_scale = m
                step = [x * m for x in step]
                if damp:
                    d_step = [x * m for x in d_step]
                    b_step = [x * m for x in b_step]
            if damp:
                # projection onto the box 0 <= D <= D_max, |b| <= b_max: the clamp (diagonal Gamma)
                for i in range(3):
                    d[i] = min(max(d[i] + d_step[i], 0.0), self.damping_max[i])
                    b[i] = min(max(b[i] + b_step[i], -self.bias_max[i]), self.bias_max[i])
            if self.modification is None:
                for c in range(n):
                    j[c] += step[c]
            else:
                self.estimate = self.modification(j, step, ex, ey, ez, dt)

        # Advance the actuator-model reference to the next sample, exactly: over the step the
        # reference rises linearly (w_ref_dot = a constant, the reference model's mean acceleration),
        # so w_m = G w_ref obeys w_m' = (w_ref(s) - w_m) / tau_m with w_ref(s) = w_ref + a s, whose
        # solution at s = dt is  w_m + beta (w_ref - w_m) + a (dt - tau_m beta).  The last term is the
        # motors' response within the step (a zero-order-hold model of it lagged the plant by one
        # sample and biased the estimate high, e.g. 30 % on square-wave yaw at K = 0.1).
        if beta < 1.0:
            lead = dt - self.actuator_tau * beta
            wm[0] += (wrx - wm[0]) * beta + ax * lead
            wm[1] += (wry - wm[1]) * beta + ay * lead
            wm[2] += (wrz - wm[2]) * beta + az * lead
        return tx, ty, tz

    def lyapunov(self, inertia_true) -> float:
        """V of eq. 5.30 for a known true inertia (diagonal or 6-vector): for tests and analysis."""
        jt = list(inertia_true) + ([0.0, 0.0, 0.0] if len(inertia_true) == 3 and self.n_params == 6 else [])
        e = self.error
        if len(jt) == 3:
            kinetic = jt[0] * e[0] ** 2 + jt[1] * e[1] ** 2 + jt[2] * e[2] ** 2
        else:
            jxx, jyy, jzz, jyz, jxz, jxy = jt
            ex, ey, ez = e
            kinetic = (jxx * ex * ex + jyy * ey * ey + jzz * ez * ez
                       + 2.0 * (jxy * ex * ey + jxz * ex * ez + jyz * ey * ez))
        param = sum((self.estimate[c] - jt[c]) ** 2 / self.gamma[c] for c in range(self.n_params) if self.gamma[c] > 0)
        return 0.5 * (kinetic + param)


def _triple(value, name):
    if hasattr(value, "__len__"):
        out = [float(x) for x in value]
        if len(out) != 3:
            raise ValueError(f"{name} needs 3 entries, got {len(out)}")
        return out
    return [float(value)] * 3
