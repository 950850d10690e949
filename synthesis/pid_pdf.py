"""PID by pole placement and pseudo-derivative feedback (PDF) under motor-torque saturation, one joint.

I. Ž. Nikolić, I. Milivojević, "Application of Pseudo-Derivative Feedback in Industrial Robots
Controllers", Facta Universitatis 2(8), 1998, sections 3-4. Single-joint model of eq (2) (L neglected):
``J_ef θ'' + (B_ef + b) θ' = K_i u / (N R) - M_P/N²`` with θ the load angle (rad), u the motor volts.

Controller gains are in the paper's controller units (eq (13) with K_θ in V/rad):

- PID: ``u = K_θ (K_P e + K_I ∫e + K_D de/dt)``, e = θ_d - θ. The derivative kick of a step reference
  is a Dirac impulse in u; a saturating actuator delivers none of it, so it is dropped (for a step the
  D term acts on -θ'; for smooth references on e). The peak torque of a step is then the P kick
  ``K_i K_θ K_P θ_d / R`` at t = 0+.
- PDF, eq (29): ``u = K_θ K_I ∫e - K_D1 θ - K_D2 θ'``.

Motor torque reported and limited is the stall torque of the command, ``M = K_i u / R`` (equal to the
electromagnetic torque at rest, where the peaks occur).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from servosynth.plants.nikolic import DCMotor, JointModel


@dataclass(frozen=True)
class StepResponse:
    """Single-joint step response: time (s), load angle (rad), motor torque command M (N·m)."""

    t: np.ndarray
    theta: np.ndarray
    torque: np.ndarray
    step: float

    @property
    def overshoot(self) -> float:
        """Largest excursion beyond the target, fraction of the step."""
        return float(max(0.0, (self.theta.max() - self.step) / self.step))

    @property
    def peak_torque(self) -> float:
        return float(np.abs(self.torque).max())

    def settling_time(self, band: float = 0.02) -> float:
        out = np.abs(self.theta - self.step) > band * abs(self.step)
        if not out.any():
            return 0.0
        k = np.nonzero(out)[0][-1]
        return float(self.t[min(k + 1, len(self.t) - 1)])

    def plot(self):
        import matplotlib.pyplot as plt

        fig, (a1, a2) = plt.subplots(2, 1, sharex=True)
        a1.plot(self.t, self.theta)
        a1.axhline(self.step, ls=":", c="k")
        a1.set_ylabel("θ, rad")
        a2.plot(self.t, self.torque)
        a2.set_ylabel("M, N·m")
        a2.set_xlabel("t, s")
        return fig


def _closed_loop(joint: JointModel, J_ef: float, K_int: float, K_pos: float, K_vel: float):
    """States (∫e, θ, θ'); command ``u = K_int ∫e - K_pos θ - K_vel θ' + feedthrough``."""
    g = joint.gain
    Bt = joint.B_ef + joint.b
    return np.array(
        [
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [g * K_int / J_ef, -g * K_pos / J_ef, -(Bt + g * K_vel) / J_ef],
        ]
    )


def _expm(X: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: Taylor series after scaling, then squaring.

    scipy's expm costs ~20 ms per 4x4 call here (thread start-up); this is ~50 µs and exact to
    rounding for the step sizes used (series of 18 terms on a matrix scaled to norm ≤ 0.5).
    """
    nrm = np.abs(X).sum(axis=0).max()
    k = max(0, int(np.ceil(np.log2(nrm / 0.5)))) if nrm > 0.5 else 0
    Y = X / 2.0**k
    E = np.eye(len(X))
    term = np.eye(len(X))
    for i in range(1, 19):
        term = term @ Y / i
        E = E + term
    for _ in range(k):
        E = E @ E
    return E


def _simulate(A, r_col, cu, du, step, t_final, n):
    """Exact response of ``x' = A x + r_col·step`` on a uniform grid; ``u = cu·x + du·step``.

    Rows ``x_k = E^k x_0`` are filled by doubling (``x_{m..2m} = x_{0..m} (E^m)^T``).
    """
    t = np.linspace(0.0, t_final, n)
    M = np.zeros((4, 4))
    M[:3, :3] = A
    M[:3, 3] = r_col * step
    E = _expm(M * (t[1] - t[0]))
    X = np.empty((n, 4))
    X[0] = [0.0, 0.0, 0.0, 1.0]
    m, P = 1, E
    while m < n:
        k = min(m, n - m)
        X[m : m + k] = X[:k] @ P.T
        m += k
        P = P @ P
    return t, X[:, :3], X[:, :3] @ cu + du * step


def _horizon(A) -> float:
    slow = np.abs(np.linalg.eigvals(A).real).min()
    return 15.0 / max(slow, 1e-6)


@dataclass(frozen=True)
class PIDDesign:
    """PID gains of eqs (17)-(19) and (13) (controller units, K_θ = ``K_theta`` V/rad)."""

    name: str
    K_P: float
    K_I: float
    K_D: float
    omega_n: float  # rad/s
    zeta: float
    p3: float  # rad/s, third pole distance
    J_ef: float  # kg·m², design inertia (J_ef max)
    K_theta: float
    peak_torque: float  # N·m, single-joint step peak (derivative kick dropped)
    step: float  # rad
    iterations: int
    seconds: float

    def poles(self, joint: JointModel, J_ef: float | None = None) -> np.ndarray:
        J = self.J_ef if J_ef is None else J_ef
        s = joint.gain * self.K_theta
        return np.roots([J, joint.B_ef + joint.b + s * self.K_D, s * self.K_P, s * self.K_I])


def pid_gains(
    joint: JointModel, omega_n: float, zeta: float = 1.0, p3_factor: float = 6.0, K_theta: float = 1.0
) -> tuple[float, float, float]:
    """``(K_P, K_I, K_D)`` placing ``(s² + 2ζω_n s + ω_n²)(s + p3)``, p3 = p3_factor·ζω_n, at J_ef max."""
    J = joint.J_ef_max
    p3 = p3_factor * zeta * omega_n
    s = joint.gain * K_theta
    K_D = (J * (p3 + 2 * zeta * omega_n) - joint.B_ef - joint.b) / s
    K_P = J * (2 * zeta * omega_n * p3 + omega_n**2) / s
    K_I = J * p3 * omega_n**2 / s
    return K_P, K_I, K_D


def pid_step(joint: JointModel, K_P, K_I, K_D, step=1.0, J_ef=None, K_theta=1.0, n=3000) -> StepResponse:
    """Linear single-joint step response of the PID loop (no saturation; derivative kick dropped)."""
    J = joint.J_ef_max if J_ef is None else J_ef
    k = K_theta
    A = _closed_loop(joint, J, k * K_I, k * K_P, k * K_D)
    g = joint.gain
    r_col = np.array([1.0, 0.0, g * k * K_P / J])
    t, X, u = _simulate(A, r_col, np.array([k * K_I, -k * K_P, -k * K_D]), k * K_P, step, _horizon(A), n)
    return StepResponse(t, X[:, 1], joint.motor.K_i * u / joint.motor.R, step)


def pid_pole_placement(
    joint: JointModel,
    step: float = 1.0,
    zeta: float = 1.0,
    p3_factor: float = 6.0,
    K_theta: float = 1.0,
    omega_n: float | None = None,
    rtol: float = 1e-6,
) -> PIDDesign:
    """Raise ω_n until the single-joint step of size ``step`` brings the motor to ``M_max`` (bisection).

    With ``omega_n`` given, the gains are placed at that ω_n without the search.
    """
    t0 = time.perf_counter()

    def peak(w):
        return pid_step(
            joint, *pid_gains(joint, w, zeta, p3_factor, K_theta), step, K_theta=K_theta
        ).peak_torque

    it = 0
    if omega_n is None:
        lo, hi = 1e-3, 1.0
        while peak(hi) < joint.motor.M_max:
            lo, hi = hi, 2 * hi
            it += 1
            if hi > 1e4:
                raise ValueError(f"{joint.name}: M_max not reached for ω_n up to 1e4 rad/s")
        while hi - lo > rtol * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if peak(mid) < joint.motor.M_max else (lo, mid)
            it += 1
        omega_n = lo
    K_P, K_I, K_D = pid_gains(joint, omega_n, zeta, p3_factor, K_theta)
    return PIDDesign(
        joint.name,
        K_P,
        K_I,
        K_D,
        omega_n,
        zeta,
        p3_factor * zeta * omega_n,
        joint.J_ef_max,
        K_theta,
        peak(omega_n),
        step,
        it,
        time.perf_counter() - t0,
    )


def pdf_K_D1(motor: DCMotor, theta_d_max: float, c: float = 8.0) -> float:
    """K_D1 from the torque-saturation relation (27): ``c M_max R / (K_i θ_d max)`` (V/rad).

    Eq (27) is misprinted as a copy of (26); c = 8 reproduces Table 2 (170 and 127.6). The K_D1 θ
    term alone, at θ_d max, then asks for c times the stall voltage; the source of c is not given.
    """
    return c * motor.M_max * motor.R / (motor.K_i * theta_d_max)


def pdf_K_D2(joint: JointModel, K_D1: float, zeta_i: float = 0.707, J_ef: float | None = None) -> float:
    """Eq (28): K_D2 giving the inner loop (25) the damping ζ_i at J_ef (default J_ef max), V·s/rad."""
    J = joint.J_ef_max if J_ef is None else J_ef
    m = joint.motor
    return (
        2 * zeta_i * np.sqrt(m.K_i * K_D1 * m.R * J * joint.N) - (joint.B_ef + joint.b) * m.R * joint.N
    ) / m.K_i


def pdf_step(joint: JointModel, K_I, K_D1, K_D2, step=1.0, J_ef=None, K_theta=1.0, n=3000) -> StepResponse:
    """Linear single-joint step response of the PDF loop (no saturation)."""
    J = joint.J_ef_max if J_ef is None else J_ef
    A = _closed_loop(joint, J, K_theta * K_I, K_D1, K_D2)
    cu = np.array([K_theta * K_I, -K_D1, -K_D2])
    t, X, u = _simulate(A, np.array([1.0, 0.0, 0.0]), cu, 0.0, step, _horizon(A), n)
    return StepResponse(t, X[:, 1], joint.motor.K_i * u / joint.motor.R, step)


def pdf_step_saturated(
    joint: JointModel, K_I, K_D1, K_D2, step=1.0, J_ef=None, K_theta=1.0, t_final=None, n=2000
) -> StepResponse:
    """PDF step with the motor command clipped at ±M_max (integrator runs on, as the paper's loop)."""
    from scipy.integrate import solve_ivp

    J = joint.J_ef_max if J_ef is None else J_ef
    A = _closed_loop(joint, J, K_theta * K_I, K_D1, K_D2)
    m = joint.motor
    Bt = joint.B_ef + joint.b
    g = joint.gain

    def u_of(x):
        return np.clip(K_theta * K_I * x[0] - K_D1 * x[1] - K_D2 * x[2], -m.u_max, m.u_max)

    def f(t, x):
        return [step - x[1], x[2], (g * u_of(x) - Bt * x[2]) / J]

    tf = _horizon(A) if t_final is None else t_final
    t = np.linspace(0, tf, n)
    sol = solve_ivp(f, (0, tf), [0.0, 0.0, 0.0], t_eval=t, rtol=1e-8, atol=1e-10, max_step=tf / 400)
    u = np.array([u_of(x) for x in sol.y.T])
    return StepResponse(sol.t, sol.y[1], m.K_i * u / m.R, step)


@dataclass(frozen=True)
class KISearch:
    """Largest K_I with no overshoot and no saturation on a step (bisection on the linear response)."""

    K_I: float
    limit: str  # "overshoot" or "saturation": which condition bounds K_I
    overshoot: float  # at K_I, fraction
    peak_torque: float  # at K_I, N·m
    iterations: int
    seconds: float


def pdf_max_K_I(
    joint: JointModel,
    K_D1: float,
    K_D2: float,
    step: float = 1.0,
    overshoot_tol: float = 1e-3,
    J_ef: float | None = None,
    K_theta: float = 1.0,
    rtol: float = 1e-4,
) -> KISearch:
    """Bisection for the largest K_I with overshoot ≤ overshoot_tol and peak |M| ≤ M_max.

    Both overshoot and peak torque grow with K_I on this loop, so the feasible set is an interval.
    """
    t0 = time.perf_counter()

    def check(K):
        r = pdf_step(joint, K, K_D1, K_D2, step, J_ef, K_theta)
        return r.overshoot <= overshoot_tol, r.peak_torque <= joint.motor.M_max, r

    lo, hi, it = 0.0, 1.0, 0
    while all(check(hi)[:2]):
        lo, hi = hi, 2 * hi
        it += 1
        if hi > 1e9:
            raise ValueError(f"{joint.name}: no bound on K_I found")
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        ok_os, ok_sat, _ = check(mid)
        lo, hi = (mid, hi) if ok_os and ok_sat else (lo, mid)
        it += 1
    ok_os, ok_sat, r = check(hi)
    limit = "overshoot" if not ok_os else "saturation"
    rl = check(lo)[2]
    return KISearch(lo, limit, rl.overshoot, rl.peak_torque, it, time.perf_counter() - t0)


def _pdf_rhs(x, KI, K_D1, K_D2, step, g, Bt, J, K_theta):
    import casadi as ca

    u = K_theta * KI * x[0] - K_D1 * x[1] - K_D2 * x[2]
    return ca.vertcat(step - x[1], x[2], (g * u - Bt * x[2]) / J)


@dataclass(frozen=True)
class KINLP:
    """CasADi/IPOPT cross-check: max K_I s.t. θ_k ≤ θ_d(1 + tol), |M_k| ≤ M_max on an RK4 grid."""

    K_I: float
    status: str
    iterations: int
    active: str  # "overshoot" or "saturation"
    seconds: float


def pdf_max_K_I_nlp(
    joint: JointModel,
    K_D1: float,
    K_D2: float,
    step: float = 1.0,
    overshoot_tol: float = 1e-3,
    J_ef: float | None = None,
    K_theta: float = 1.0,
    K_I0: float | None = None,
    passes: int = 2,
) -> KINLP:
    """Single-shooting NLP over K_I (one variable, two constraints per RK4 step), solved by IPOPT.

    Starts from ``K_I0`` (default K_D1, independent of the bisection). Each pass takes the horizon
    (15 slowest time constants) and the RK4 step (0.25 / fastest pole, at most 1500 steps; 300 in
    the coarse first pass) from the loop at the current K_I and re-solves from there, so the grid
    fits the answer and not the guess.
    """
    t0 = time.perf_counter()
    J = joint.J_ef_max if J_ef is None else J_ef
    K = K_D1 if K_I0 is None else K_I0
    it = 0
    for k in range(passes):
        A = _closed_loop(joint, J, K_theta * K, K_D1, K_D2)
        t_final = _horizon(A)
        n_cap = 1500 if k == passes - 1 else 300  # a coarse first pass, a fine last one
        n = int(min(n_cap, max(300, np.ceil(t_final * np.abs(np.linalg.eigvals(A)).max() / 0.25))))
        K, status, k_it, active = _nlp_once(joint, K_D1, K_D2, step, overshoot_tol, J, K_theta, K, t_final, n)
        it += k_it
    return KINLP(K, status, it, active, time.perf_counter() - t0)


def _nlp_once(joint, K_D1, K_D2, step, overshoot_tol, J, K_theta, K_I0, t_final, n):
    import casadi as ca

    m = joint.motor
    g, Bt = joint.gain, joint.B_ef + joint.b
    h = t_final / n
    y = ca.MX.sym("y")  # K_I = K_I0·e^y keeps IPOPT well scaled over decades of K_I
    xs, ks = ca.SX.sym("x", 3), ca.SX.sym("k")
    k1 = _pdf_rhs(xs, ks, K_D1, K_D2, step, g, Bt, J, K_theta)
    k2 = _pdf_rhs(xs + h / 2 * k1, ks, K_D1, K_D2, step, g, Bt, J, K_theta)
    k3 = _pdf_rhs(xs + h / 2 * k2, ks, K_D1, K_D2, step, g, Bt, J, K_theta)
    k4 = _pdf_rhs(xs + h * k3, ks, K_D1, K_D2, step, g, Bt, J, K_theta)
    F = ca.Function("F", [xs, ks], [xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)]).mapaccum(n)
    KI = K_I0 * ca.exp(y)
    X = F(ca.DM.zeros(3), ca.repmat(KI, 1, n))
    th = [(X[1, :] / step - (1 + overshoot_tol)).T]
    M = [(m.K_i / m.R * (K_theta * KI * X[0, :] - K_D1 * X[1, :] - K_D2 * X[2, :]) / m.M_max).T]
    nlp = {"x": y, "f": -y, "g": ca.vertcat(*th, *M)}
    lbg = np.r_[np.full(n, -np.inf), np.full(n, -1.0)]
    ubg = np.r_[np.zeros(n), np.ones(n)]
    opts = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": 0,
        "ipopt.tol": 1e-10,
        "show_eval_warnings": False,
    }
    S = ca.nlpsol("S", "ipopt", nlp, opts)
    sol = S(x0=0.0, lbx=-10.0, ubx=10.0, lbg=lbg, ubg=ubg)
    st = S.stats()
    gv = np.array(sol["g"]).ravel()
    active = "overshoot" if -gv[:n].max() < 1.0 - np.abs(gv[n:]).max() else "saturation"
    return K_I0 * float(np.exp(float(sol["x"]))), st["return_status"], int(st.get("iter_count", -1)), active


@dataclass(frozen=True)
class PDFDesign:
    """PDF gains of section 4.2 (controller units) with how K_I was bounded."""

    name: str
    K_I: float
    K_D1: float
    K_D2: float
    zeta_i: float
    J_ef: float
    K_I_search: KISearch
    step: float
    seconds: float


def pdf_design(
    joint: JointModel,
    theta_d_max: float = np.pi / 2,
    step: float = 1.0,
    zeta_i: float = 0.707,
    c: float = 8.0,
    overshoot_tol: float = 1e-3,
    K_theta: float = 1.0,
) -> PDFDesign:
    """Eq (27) for K_D1, eq (28) for K_D2 at J_ef max, then the largest admissible K_I for ``step``."""
    t0 = time.perf_counter()
    K_D1 = pdf_K_D1(joint.motor, theta_d_max, c)
    K_D2 = pdf_K_D2(joint, K_D1, zeta_i)
    s = pdf_max_K_I(joint, K_D1, K_D2, step, overshoot_tol, K_theta=K_theta)
    return PDFDesign(joint.name, s.K_I, K_D1, K_D2, zeta_i, joint.J_ef_max, s, step, time.perf_counter() - t0)


@dataclass(frozen=True)
class KISchedule:
    """K_I*(θ_d): the largest admissible K_I per step size, and what a fixed K_I does at each step."""

    steps: np.ndarray  # rad
    K_I: np.ndarray
    limits: tuple[str, ...]
    fixed_K_I: float
    fixed_overshoot: np.ndarray  # fraction, saturated single-joint loop with the fixed K_I
    scheduled_overshoot: np.ndarray  # fraction, with K_I*(θ_d)
    seconds: float

    def K_I_at(self, step: float) -> float:
        """Interpolated schedule (clamped at the ends)."""
        return float(np.interp(abs(step), self.steps, self.K_I))

    def plot(self):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots()
        ax.plot(self.steps, self.K_I, "o-", label="K_I*(θ_d)")
        ax.axhline(self.fixed_K_I, ls=":", c="k", label="fixed K_I")
        ax.set_xlabel("step θ_d, rad")
        ax.set_ylabel("K_I")
        ax.legend()
        return fig


def pdf_K_I_schedule(
    joint: JointModel,
    K_D1: float,
    K_D2: float,
    steps,
    fixed_K_I: float,
    overshoot_tol: float = 1e-3,
    K_theta: float = 1.0,
) -> KISchedule:
    """Largest admissible K_I per step size; the fixed and the scheduled K_I simulated with saturation."""
    t0 = time.perf_counter()
    steps = np.sort(np.asarray(steps, float))
    found = [pdf_max_K_I(joint, K_D1, K_D2, s, overshoot_tol, K_theta=K_theta) for s in steps]
    K = np.array([f.K_I for f in found])
    fixed_os = np.array(
        [pdf_step_saturated(joint, fixed_K_I, K_D1, K_D2, s, K_theta=K_theta).overshoot for s in steps]
    )
    sched_os = np.array(
        [
            pdf_step_saturated(joint, k, K_D1, K_D2, s, K_theta=K_theta).overshoot
            for k, s in zip(K, steps, strict=True)
        ]
    )
    return KISchedule(
        steps, K, tuple(f.limit for f in found), fixed_K_I, fixed_os, sched_os, time.perf_counter() - t0
    )


@dataclass(frozen=True)
class JointDesign:
    """PID and PDF design of one joint, with the time each step took (s)."""

    joint: JointModel
    pid: PIDDesign
    pdf: PDFDesign
    seconds: dict

    def plot(self):
        """PID and PDF single-joint steps at J_ef max and J_ef min (linear, no saturation)."""
        import matplotlib.pyplot as plt

        j, p, f = self.joint, self.pid, self.pdf
        fig, (a1, a2) = plt.subplots(2, 1, sharex=True)
        for J, ls in ((j.J_ef_max, "-"), (j.J_ef_min, "--")):
            rp = pid_step(j, p.K_P, p.K_I, p.K_D, p.step, J, p.K_theta)
            rf = pdf_step(j, f.K_I, f.K_D1, f.K_D2, f.step, J, p.K_theta)
            for r, name in ((rp, "PID"), (rf, "PDF")):
                a1.plot(r.t, r.theta, ls, label=f"{name}, J_ef = {J:.3g}")
                a2.plot(r.t, r.torque, ls)
        a2.axhline(j.motor.M_max, c="k", ls=":")
        a1.set_ylabel("θ, rad")
        a2.set_ylabel("M, N·m")
        a2.set_xlabel("t, s")
        a1.legend(fontsize="small")
        a1.set_title(j.name)
        return fig


def design_joint(
    joint: JointModel,
    step: float = 1.0,
    zeta: float = 1.0,
    p3_factor: float = 6.0,
    K_theta: float = 1.0,
    theta_d_max: float = np.pi / 2,
    c: float = 8.0,
    zeta_i: float = 0.707,
    overshoot_tol: float = 1e-3,
) -> JointDesign:
    """Section 3 (PID) and section 4.2 (PDF) for one joint."""
    pid = pid_pole_placement(joint, step, zeta, p3_factor, K_theta)
    t0 = time.perf_counter()
    K_D1 = pdf_K_D1(joint.motor, theta_d_max, c)
    K_D2 = pdf_K_D2(joint, K_D1, zeta_i)
    t_kd = time.perf_counter() - t0
    s = pdf_max_K_I(joint, K_D1, K_D2, step, overshoot_tol, K_theta=K_theta)
    pdf = PDFDesign(joint.name, s.K_I, K_D1, K_D2, zeta_i, joint.J_ef_max, s, step, t_kd + s.seconds)
    return JointDesign(
        joint, pid, pdf, {"pid_pole_placement": pid.seconds, "pdf_K_D": t_kd, "pdf_K_I": s.seconds}
    )
