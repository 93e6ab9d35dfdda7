"""The storage function of errata 13, watched from the measurements, with the allowances the
measurements and the model call for.

Along the closed loop with a fixed target q*, errata 13's storage function
    V = 1/2 psidot^T M psidot + 1/2 qt^T K qt + G(q) - G(q*) - g(q*)^T qt
        + 1/2 k_c Delta_l^2 + 1/2 k_e delta^2 [delta < 0] - 1/2 k_s min(DeltaL(q), 0)^2   (S1)
satisfies dV/dt = -psidot^T diag(D, d_c) psidot <= 0: energy shaping cannot add energy.
A rise means energy enters from where it must not (a wrong gain or sign, a disturbance,
a sensor lying about the bends).

The supervisor measures only the bends (FBG), not the coil's state, so it evaluates the
catheter's part (M_q the catheter's own inertia, m_c = 0)
    V_q = 1/2 qdot^T M_q qdot + 1/2 qt^T K qt + G(q) - G(q*) - g(q*)^T qt            (S2)
and bounds what it cannot see.

Unmeasured coil, model mismatch. For a given total compression DeltaL (wall plus coil
spring in series), the coil's energy V_c = 1/2 k_c' Delta_l^2 + 1/2 k_e' delta^2 + its
kinetic energy is smallest when the coil is at rest and the two springs carry the same
force, V_c >= 1/2 k_s' s with s = min(DeltaL(q), 0)^2 and k_s' the patient's true series
stiffness. With E_dyn = V_c - 1/2 k_s' s >= 0 (the coil's dynamic energy) and the model's
k_s in the last term of (S1), the true V of a plant with k_s' = k_s + kappa is
    V = V_q + kappa/2 s + E_dyn,           so  V_kappa := V_q + kappa/2 s <= V.           (S3)
V is non-increasing, hence for any earlier time a of the watch
    V_kappa(t) - V_kappa(a) <= E_dyn(a).                                                (S4)
The mismatch bound eps (``supervisor.storage_model_mismatch``) on k_e and k_c gives
k_s' in [(1 - eps) k_s, (1 + eps) k_s] (k_s' increases in both), so kappa in
[-eps k_s, eps k_s]. A rise is a fault only when (S4) fails for every kappa of that range:
the rule watches V_kappa on a grid of KAPPA_POINTS values (spacing dk) and breaks when all
of them rose. The true kappa lies within dk/2 of a grid point, and V_kappa - V_kappa' =
(kappa - kappa')/2 s, so the grid costs at most
    dk/4 s_max                                                                           (S5)
(s_max: the largest s of the watch), added to the limit. E_dyn(a) cannot be computed from
the bends (the coil mode, 14 rad/s with 9 % damping, is not measured): ``rise_limit``
(``supervisor.storage_rise``) is the declared bound on it (measured: <= 1.2e-5 J for the
nominal plant, 3.4e-5 J for k_e, k_c x0.8).

Sensor noise. q and qdot come from a quadratic least-squares fit over the last N FBG
samples (``window``), evaluated at the window's mean time t_m (value and slope there are
exact for a cubic/quadratic path). With weights c_i, d_i of the value and slope,
    qhat = sum c_i q_i,   qhatdot = sum d_i q_i                                          (S6)
and independent bend noise of standard deviation sigma (``supervisor.storage_fbg_noise``:
q1 = q0 + dq1 and q2 = q1 + dq2 carry n1 and n1 + n2), the error of V_kappa is to first
order dV = a^T dqhat + b^T dqhatdot with a = dV_kappa/dq, b = M_q qhatdot; its variance
    var dV = sigma^2 [A1^2 C + 2 A1 B1 X + B1^2 D + a2^2 C + 2 a2 b2 X + b2^2 D]          (S7)
with A1 = a1 + a2, B1 = b1 + b2, C = sum c_i^2, D = sum d_i^2, X = sum c_i d_i. The
second-order terms have the mean
    E2 = sigma^2/2 [D (m11 + 2 m12 + 2 m22) + 2 k C]                                   (S8)
(a constant bias that cancels in a rise; NOISE_SIGMAS^2 E2 covers its spread). The rule
compares a lower bound of V_kappa now with the lowest upper bound of the watch: a rise
counts as real only beyond NOISE_SIGMAS (sd(t) + sd(a)). sd is computed at both ends of
the kappa range (var dV is convex in kappa, so they bound every kappa between).

Delay. The plant applies the law evaluated on a sample up to tau_d old (the control
period's hold, the FBG latency, in realtime the transport delay ``delay`` and a stalled
node holding its command). With a fixed q*, the law's only state-dependent part is the
compression term grad W(q), W = 1/2 k_s s (errata 11), so the applied torque differs from
the law at q(t) by grad W(q(t - tau)) - grad W(q(t)), which adds the power
    P_d = qdot^T (grad W(q(t - tau)) - grad W(q(t))) <= max_j qhatdot_k^T (gW_{k-j} - gW_k)  (S9)
over the samples j back to tau_d. Its positive part, accumulated over the watch (A), is
allowed; to first order P_d = -tau qdot^T hess W qdot, mostly dissipative, so A stays
small. Right after the watch (re)starts, the plant may still apply torques of before (none
at start-up, the old target after a move): the watch compares only samples whose fit time
t_m is at least tau_d after the start.

The watch restarts whenever q* moves by more than ``target_tolerance`` (growth, base
motion): V is a storage function only for a fixed target. It breaks when, for every kappa,
    [V_kappa(t) - A(t) - Z sd(t)] - min_a [V_kappa(a) - A(a) + Z sd(a)]
        > rise_limit + dk/4 s_max + Z^2 E2                                              (S10)
with Z = NOISE_SIGMAS.
"""

from __future__ import annotations

import math
from collections import deque
from itertools import islice
from operator import mul, sub

from coil_deploy.core.model.catheter import Model
from coil_deploy.core.params.views import params

NOISE_SIGMAS = 4.5      # Z of (S10): Z (sd_t + sd_a) >= Z sqrt(2) sd of the difference of two
                        # fit errors: P(false rise) <= Phi_c(6.36) = 1e-10 per compared pair
KAPPA_POINTS = 33       # grid of (S5): dk/4 s_max <= 1.2e-5 J at |F_e| = 0.2 N, eps = 0.2


def catheter_storage(model: Model, q: tuple[float, float], qdot: tuple[float, float],
                     q_star: tuple[float, float]) -> float:
    """V_q (S2: errata 13 without the unmeasured coil terms), J."""
    k, ml2 = model.k, model.m * model.l * model.l
    mgl = model.m * model.g * model.l
    # M_q: the 2x2 catheter block of M(psi) with m_c = 0 (Eq. 2-28 corrected)
    m11, m12, m22 = ml2 * 4.0 / 3.0, 0.5 * ml2 * math.cos(q[1] - q[0]), ml2 / 3.0
    kinetic = 0.5 * (m11 * qdot[0] ** 2 + 2.0 * m12 * qdot[0] * qdot[1] + m22 * qdot[1] ** 2)
    e1, e2 = q[0] - q_star[0], q[1] - q_star[1]
    springs = 0.5 * (2.0 * k * e1 * e1 - 2.0 * k * e1 * e2 + k * e2 * e2)   # K = k[[2,-1],[-1,1]]
    gravity = mgl * (1.5 * (math.sin(q[0]) - math.sin(q_star[0]))
                     + 0.5 * (math.sin(q[1]) - math.sin(q_star[1])))
    g_star = mgl * (1.5 * math.cos(q_star[0]) * e1 + 0.5 * math.cos(q_star[1]) * e2)
    return kinetic + springs + gravity - g_star


def storage_gradient(model: Model, q: tuple[float, float], qdot: tuple[float, float],
                     q_star: tuple[float, float]) -> tuple[tuple[float, float],
                                                           tuple[float, float]]:
    """(dV_q/dq, dV_q/dqdot = M_q qdot) of (S2), for (S7)."""
    k, ml2 = model.k, model.m * model.l * model.l
    mgl = model.m * model.g * model.l
    m11, m22 = ml2 * 4.0 / 3.0, ml2 / 3.0
    m12, dm12 = 0.5 * ml2 * math.cos(q[1] - q[0]), 0.5 * ml2 * math.sin(q[1] - q[0])
    e1, e2 = q[0] - q_star[0], q[1] - q_star[1]
    kin = dm12 * qdot[0] * qdot[1]                     # d/dq1 of m12 qd1 qd2; -kin for q2
    a1 = kin + k * (2.0 * e1 - e2) + 1.5 * mgl * (math.cos(q[0]) - math.cos(q_star[0]))
    a2 = -kin + k * (e2 - e1) + 0.5 * mgl * (math.cos(q[1]) - math.cos(q_star[1]))
    b1 = m11 * qdot[0] + m12 * qdot[1]
    b2 = m12 * qdot[0] + m22 * qdot[1]
    return (a1, a2), (b1, b2)


def compression_and_gradient(model: Model, q: tuple[float, float], t_c: float, w: float
                             ) -> tuple[float, tuple[float, float]]:
    """DeltaL(q) (errata 11, as the joint controller computes it) and dDeltaL/dq = -J^T u."""
    l = model.l
    lw = l + w
    c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
    tx = model.x0 + lw * model.cos_q0 + l * (c1 + c2)
    ty = model.y0 + lw * model.sin_q0 + l * (s1 + s2)
    rx, ry = model.xe - tx, model.ye - ty
    rho = math.hypot(rx, ry)
    ux, uy = rx / rho, ry / rho
    return (rho - (t_c + model.dl0 + model.delta_max),
            (-l * (-s1 * ux + c1 * uy), -l * (-s2 * ux + c2 * uy)))


def fit_weights(times: list[float]) -> tuple[list[float], list[float], float]:
    """Weights c_i, d_i of (S6): value and slope at the mean time of a quadratic
    least-squares fit; returns (c, d, mean time)."""
    n = len(times)
    tm = sum(times) / n
    tau = [t - tm for t in times]
    s1 = sum(tau)
    s2 = sum(x * x for x in tau)
    s3 = sum(x ** 3 for x in tau)
    s4 = sum(x ** 4 for x in tau)
    a = ((n, s1, s2), (s1, s2, s3), (s2, s3, s4))       # normal matrix of [1, tau, tau^2]
    det = (a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
           - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
           + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]))
    # rows 0 and 1 of the inverse (adjugate / det): value and slope
    i00 = (a[1][1] * a[2][2] - a[1][2] * a[2][1]) / det
    i01 = -(a[0][1] * a[2][2] - a[0][2] * a[2][1]) / det
    i02 = (a[0][1] * a[1][2] - a[0][2] * a[1][1]) / det
    i10 = -(a[1][0] * a[2][2] - a[1][2] * a[2][0]) / det
    i11 = (a[0][0] * a[2][2] - a[0][2] * a[2][0]) / det
    i12 = -(a[0][0] * a[1][2] - a[0][2] * a[1][0]) / det
    c = [i00 + i01 * x + i02 * x * x for x in tau]
    d = [i10 + i11 * x + i12 * x * x for x in tau]
    return c, d, tm


class StorageMonitor:
    """V_kappa (S3) must not rise, beyond the allowances of (S10), above its lowest value
    since q* last moved.

    ``noise``: FBG bend noise sigma (rad); ``mismatch``: eps on k_e and k_c (-);
    ``delay``: tau_d (s); ``window``: FBG samples per fit (>= 3).
    """

    def __init__(self, model: Model, rise_limit: float, target_tolerance: float,
                 noise: float = 0.0, mismatch: float = 0.0, delay: float = 0.0,
                 window: int = 3) -> None:
        if window < 3:
            raise ValueError(f'storage watch window of {window} samples: a quadratic fit '
                             'needs at least 3')
        if not (noise >= 0.0 and 0.0 <= mismatch < 1.0 and delay >= 0.0):
            raise ValueError(f'storage watch: noise {noise}, mismatch {mismatch}, delay '
                             f'{delay} must be >= 0 (mismatch < 1)')
        self.model = model
        self.rise_limit, self.target_tolerance = rise_limit, target_tolerance
        self.noise, self.mismatch, self.delay, self.window = noise, mismatch, delay, window
        ks = model.k_s
        n = KAPPA_POINTS if mismatch > 0.0 else 1
        self.kappas = [ks * mismatch * (2.0 * i / (n - 1) - 1.0) for i in range(n)] \
            if n > 1 else [0.0]
        self.dk = 2.0 * ks * mismatch / (n - 1) if n > 1 else 0.0
        self._half = [0.5 * kap for kap in self.kappas]     # 0.5 kappa of (S3), as used
        # (n, dt) -> (c, d, t_m - t_0, (C, D, X)): the weights of a regular window
        self._weights: dict[tuple[int, float], tuple] = {}
        self.reset()

    def reset(self) -> None:
        self.samples: deque = deque(maxlen=self.window)      # (t, q1, q2, t_c, w)
        # the same samples by column, for the sums of (S6)
        self._t: deque = deque(maxlen=self.window)
        self._q1: deque = deque(maxlen=self.window)
        self._q2: deque = deque(maxlen=self.window)
        self.grad_w: deque = deque()                         # (t_m, grad W) for (S9)
        self.q_ref: tuple[float, float] | None = None
        self.prev: tuple[float, tuple[float, float]] | None = None     # (t, q)
        self.value = math.nan           # V_q of the fit (J)
        self.rise = -math.inf           # min over kappa of the left side of (S10), J
        self.limit = self.rise_limit    # right side of (S10) at the last compare, J
        self._restart(math.nan)

    def _restart(self, t: float) -> None:
        self.t_start = t
        self.v_min = [math.inf] * len(self.kappas)
        self.injected = 0.0             # A of (S9)
        self.s_max = 0.0
        self._prev_tm: float | None = None

    def _fit_time(self) -> float:
        """t_m of the current window (the mean sample time)."""
        return sum(self._t) / len(self._t)

    def _fit(self) -> tuple[float, tuple[float, float], tuple[float, float],
                            tuple[float, float, float]]:
        # Same operations in the same order as fit_weights and the plain sums (the sums
        # run left to right from 0, as sum() does): bitwise the reference numbers
        times = list(self._t)
        n = len(times)
        dt = (times[-1] - times[0]) / (n - 1)
        # regular: every |t_i+1 - t_i - dt| <= tol. fl(x - dt) is monotone in x, so the
        # extremes of the differences decide it exactly.
        tol = 1e-9 * max(dt, 1e-9)
        diffs = list(map(sub, islice(times, 1, None), times))
        regular = (abs(max(diffs) - dt) <= tol and abs(min(diffs) - dt) <= tol
                   and not math.isnan(sum(diffs)))         # (a NaN fails every test)
        key = (n, round(dt, 12))
        cached = self._weights.get(key) if regular else None
        if cached is not None:
            c, d, off, sums = cached
            tm = times[0] + off
        else:
            c, d, tm = fit_weights(times)
            sums = (sum(map(mul, c, c)), sum(map(mul, d, d)), sum(map(mul, c, d)))
            if regular:
                self._weights[key] = (c, d, tm - times[0], sums)
        q1s, q2s = self._q1, self._q2
        return (tm, (sum(map(mul, c, q1s)), sum(map(mul, c, q2s))),
                (sum(map(mul, d, q1s)), sum(map(mul, d, q2s))), sums)

    def update(self, t: float, q: tuple[float, float], q_star: tuple[float, float],
               t_c: float = 0.0, w: float = 0.0) -> str | None:
        """One measurement (t in s, absolute angles q) with the target q*, coil length t_c
        and base displacement w of that tick."""
        prev = self.prev
        if prev is not None and q == prev[1] and q_star == self.q_ref:
            return None                 # the same sample held (a slower sensor, a dropout)
        if prev is not None and t <= prev[0]:
            return None                 # not a newer sample
        self.prev = (t, q)
        self.samples.append((t, q[0], q[1], t_c, w))
        self._t.append(t)
        self._q1.append(q[0])
        self._q2.append(q[1])
        ref = self.q_ref
        if ref is None or max(abs(q_star[0] - ref[0]), abs(q_star[1] - ref[1])) > \
                self.target_tolerance:
            self.q_ref = q_star                          # a new target: a new watch
            self._restart(t)
        if len(self.samples) < self.window or self._fit_time() < self.t_start - self.delay:
            return None                 # (S9) looks back tau_d from t_start + tau_d at most
        m = self.model
        tm, qh, vh, (cc, dd, cd) = self._fit()
        mid = self.samples[len(self.samples) // 2]
        dl, gdl = compression_and_gradient(m, qh, mid[3], mid[4])
        compressed = min(dl, 0.0)
        s = compressed ** 2
        ks = m.k_s
        gw = (ks * compressed * gdl[0], ks * compressed * gdl[1])             # grad W
        qs = self.q_ref
        v = catheter_storage(m, qh, vh, qs)
        self.value = v
        # (S9): the worst held law over the samples back to tau_d
        gwq = self.grad_w
        gwq.append((tm, gw))
        while gwq and gwq[0][0] < tm - self.delay - 1e-12:
            gwq.popleft()
        p_d = max(vh[0] * (g[0] - gw[0]) + vh[1] * (g[1] - gw[1]) for _, g in gwq)
        if tm < self.t_start + self.delay:
            return None                 # torques of before the (re)start may still act
        prev_tm, self._prev_tm = self._prev_tm, tm
        if prev_tm is not None and tm > prev_tm:
            self.injected += max(p_d, 0.0) * (tm - prev_tm)
        # (S7) at both ends of the kappa range
        sig2 = self.noise * self.noise
        (a1, a2), (b1, b2) = storage_gradient(m, qh, vh, qs)
        sd = 0.0
        for kap in (self.kappas[0], self.kappas[-1]):
            e1 = a1 + kap * compressed * gdl[0]              # + kappa/2 ds/dq
            e2 = a2 + kap * compressed * gdl[1]
            A1, B1 = e1 + e2, b1 + b2
            var = sig2 * (A1 * A1 * cc + 2.0 * A1 * B1 * cd + B1 * B1 * dd
                          + e2 * e2 * cc + 2.0 * e2 * b2 * cd + b2 * b2 * dd)
            sd = max(sd, math.sqrt(max(var, 0.0)))
        ml2 = m.m * m.l * m.l
        e_two = 0.5 * sig2 * (dd * ml2 * (4.0 / 3.0 + 2.0 * 0.5 * math.cos(qh[1] - qh[0])
                                          + 2.0 / 3.0) + 2.0 * m.k * cc)          # (S8)
        self.s_max = max(self.s_max, s)
        z = NOISE_SIGMAS
        limit = self.rise_limit + 0.25 * self.dk * self.s_max + z * z * e_two    # (S10)
        base = v - self.injected
        first = self.v_min[0] == math.inf
        zsd = z * sd
        vks = [base + hk * s for hk in self._half]
        v_min = self.v_min
        # min(a, b) is b if b < a else a: the comprehensions below take the same values
        rise = math.inf if first else min(math.inf, *[vk - zsd - vm
                                                      for vk, vm in zip(vks, v_min)])
        self.v_min = [u if u < vm else vm for u, vm in zip([vk + zsd for vk in vks], v_min)]
        if first:
            self.rise, self.limit = -math.inf, limit
            return None
        self.rise, self.limit = rise, limit
        if rise > limit:
            return (f'storage_rise: the storage function (errata 13) rose by {rise:.3g} J '
                    f'to {v:.4g} J while the target was fixed (limit {limit:.3g} J: '
                    f'{self.rise_limit:.3g} J unmeasured coil energy, FBG noise '
                    f'{self.noise:.3g} rad, k_e/k_c mismatch +-{self.mismatch:.0%}, delay '
                    f'{self.delay * 1e3:.3g} ms): energy entered the closed loop')
        return None


def storage_options(values, realtime: bool = False) -> tuple[tuple[str, float], ...]:
    """The StorageMonitor's allowances from a parameter view (the supervisor's).

    tau_d = 1 / control.rate (the command is held for one control period) + the FBG
    latency, and in realtime + ``supervisor.storage_delay`` (transport, stalls);
    the fit spans ``supervisor.storage_window`` s of FBG samples (at least 3 samples)."""
    v = params(values)                    # typed (core/params/views.py)
    rate = min(v.sensors.fbg_rate, v.control.rate)    # samples the supervisor sees
    delay = 1.0 / v.control.rate + v.sensors.fbg_latency
    if realtime:
        delay += v.supervisor.storage_delay
    window = max(3, 1 + int(round(v.supervisor.storage_window * rate)))
    return (('noise', v.supervisor.storage_fbg_noise),
            ('mismatch', v.supervisor.storage_model_mismatch), ('delay', delay),
            ('window', window))
