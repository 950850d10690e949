"""The CVODES backend's closed loop: the loop of one robot as CasADi functions, traced from numpy code.

The robot's ``mass_matrix``/``bias_torque``, a continuous controller's ``output``/``derivative``, the
reference and the disturbance are evaluated on CasADi symbols (plain numpy arithmetic traces); every
trace is checked against the numeric function at probe points. What does not trace runs as a numeric
CasADi callback with finite-difference derivatives. CasADi is imported only when a loop is built.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CasadiLoop"]


def _sx_vector(x, n: int):
    """CasADi column from an SX/MX/DM, or from a numpy array of CasADi scalars and numbers."""
    import casadi as ca

    if isinstance(x, ca.SX | ca.MX | ca.DM):
        return ca.reshape(x, n, 1)
    arr = np.asarray(x, dtype=object).ravel()
    if arr.size != n:
        raise ValueError(f"expected {n} values, got {arr.size}")
    return ca.vertcat(*[a if isinstance(a, ca.SX) else ca.SX(float(a)) for a in arr])


def _sx_matrix(x, n: int):
    import casadi as ca

    if isinstance(x, ca.SX | ca.MX | ca.DM):
        return ca.reshape(x, n, n)
    arr = np.asarray(x, dtype=object).reshape(n, n)
    return ca.vertcat(*[ca.horzcat(*[_sx_vector(arr[i, j : j + 1], 1) for j in range(n)]) for i in range(n)])


def _scalars(x) -> np.ndarray:
    """An SX column as a numpy object array of SX scalars: what numpy code receives when traced."""
    return np.array([x[i] for i in range(x.shape[0])], dtype=object)


def _close(a, b) -> bool:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    return a.shape == b.shape and bool(np.all(np.isfinite(a))) and bool(np.allclose(a, b, 0, 1e-9 * scale))


def _trace(name, fun, shapes_in, shape_out_fns, probes):
    """``fun`` (numpy code) evaluated on CasADi SX symbols, as a Function; None if it does not trace or
    the traced function disagrees with ``fun`` at the ``probes`` (lists of numeric arguments)."""
    import warnings

    import casadi as ca

    syms = [ca.SX.sym(f"a{i}", k) for i, k in enumerate(shapes_in)]
    try:
        with warnings.catch_warnings():  # casadi's notice about numpy functions on casadi values
            warnings.simplefilter("ignore")
            out = fun(*[_scalars(s) if s.shape[0] else np.zeros(0) for s in syms])
        out = out if isinstance(out, tuple) else (out,)
        exprs = [conv(o) for conv, o in zip(shape_out_fns, out, strict=True)]
        f = ca.Function(name, syms, exprs)
        for args in probes:
            num = fun(*[np.asarray(a, float) for a in args])
            num = num if isinstance(num, tuple) else (num,)
            got = f(*args)
            got = got if isinstance(got, tuple) else (got,)
            if not all(_close(np.array(g), x) for g, x in zip(got, num, strict=True)):
                return None
        return f
    except Exception:  # anything numpy-specific (float casts, in-place buffers, branches on values)
        return None


def _callback(name, fun, shapes_in, shapes_out):
    """A numeric CasADi function calling ``fun`` (numpy in, numpy out), derivatives by finite differences."""
    import casadi as ca

    class _Numeric(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(name, {"enable_fd": True, "fd_method": "central"})

        def get_n_in(self):
            return len(shapes_in)

        def get_n_out(self):
            return len(shapes_out)

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(shapes_in[i], 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(*shapes_out[i])

        def eval(self, arg):
            out = fun(*[np.array(a, float).ravel() for a in arg])
            out = out if isinstance(out, tuple) else (out,)
            return [
                ca.DM(np.asarray(o, float).reshape(s, order="C"))
                for o, s in zip(out, shapes_out, strict=True)
            ]

    return _Numeric()


def _robot_function(robot, n: int, y0):
    """``(q, qd) -> (M, bias)`` traced, or a numeric callback; and which it is."""
    q0, qd0 = y0[:n], y0[n : 2 * n]

    def fun(q, qd):
        return robot.mass_matrix(q), robot.bias_torque(q, qd)

    rb = _trace(
        "robot",
        fun,
        [n, n],
        [lambda m: _sx_matrix(m, n), lambda b: _sx_vector(b, n)],
        [[q0, qd0], [q0 + 0.3, qd0 - 0.7]],
    )
    if rb is not None:
        return rb, "traced"
    return _callback("robot", fun, [n, n], [(n, n), (n, 1)]), "callback"


def _reference_function(loop, t0: float):
    """``(t, c) -> (q_d, qd_d, qdd_d)``: the reference's symbolic piece with its constants ``c`` as
    parameters, checked against the numbers, or a numeric callback of ``t`` (no constants); the
    function, the constants of the piece at ``t`` and which it is."""
    reference, n = loop.ref, loop.n
    if getattr(reference, "traceable", False):
        const = reference.constants
        nref = int(np.size(const(t0)))
        rf = _trace(
            "reference",
            lambda t, c: tuple(reference.symbolic(t[0], c)),
            [1, nref],
            [lambda v: _sx_vector(v, n)] * 3,
            [],
        )
        for tt in (t0, t0 + 0.37 * (1 + abs(t0))):  # the traced piece against the numbers
            if rf is not None and not all(
                _close(np.array(a), b) for a, b in zip(rf([tt], const(tt)), loop.desired(tt), strict=True)
            ):
                rf = None
        if rf is not None:
            return rf, const, "traced"
    rf = _callback("reference", lambda t, c: loop.desired(float(t[0])), [1, 0], [(n, 1)] * 3)
    return rf, (lambda t: np.zeros(0)), "callback"


def _controller_function(loop, y0, t0: float):
    """``(t, xc, q_meas, qd_meas, q_d, qd_d, qdd_d) -> (u, dxc)`` of a continuous controller, traced or
    a numeric callback; and which it is."""
    n, nc, ctrl = loop.n, loop.nc, loop.ctrl
    ref0 = loop.desired(t0)
    xc0 = y0[loop.sc]
    qm0, qdm0 = loop.measure(y0)

    def cfun(t, xc, qm, qdm, r0, r1, r2):
        tt = t[0]
        ref = (r0, r1, r2)
        return ctrl.output(tt, xc, qm, qdm, ref), ctrl.derivative(tt, xc, qm, qdm, ref)

    probes = [[[t0], xc0, qm0, qdm0, *ref0], [[t0 + 0.1], xc0 + 0.01, qm0 + 0.2, qdm0 - 0.3, *ref0]]
    shapes = [1, nc, n, n, n, n, n]
    cf = _trace("controller", cfun, shapes, [lambda v: _sx_vector(v, n), lambda v: _sx_vector(v, nc)], probes)
    if cf is not None:
        return cf, "traced"
    return _callback("controller", cfun, shapes, [(n, 1), (nc, 1)]), "callback"


def _disturbance_function(dist, n: int, t0: float):
    """``t -> (n,)`` disturbance torque, traced or a numeric callback; and which it is."""
    df = _trace("disturbance", lambda t: dist(t[0]), [1], [lambda v: _sx_vector(v, n)], [[[t0]]])
    if df is not None:
        return df, "traced"
    return _callback("disturbance", lambda t: dist(float(t[0])), [1], [(n, 1)]), "callback"


class CasadiLoop:
    """The closed loop of one robot as CasADi functions of the normalised piece time ``s`` in [0, 1]
    (``t = t_a + L s``), the state and the piece parameters ``p = [u_hold, stuck, f_slide, dir, t_a, L,
    reference constants]``; CVODES integrators on grids of 1, 2, 4, ... points, made on demand.

    Parameters
    ----------
    loop : ClosedLoop
        The numeric loop (blocks, limits, friction mode, held command).
    robot : object
        The robot of this loop (one per payload of a schedule).
    opts : Cvodes
        The strategy (tolerance factor, step limit).
    rtol, atol : float
        Tolerances asked for.
    bounds : tuple
        ``(q_bound, qd_bound, error_bound)``, the divergence indicator.
    need_ref : bool
        The pieces read the reference (a continuous controller, or the error bound).
    y0 : ndarray
        A state to probe the traces at.
    t0 : float
        A time to probe the traces at, s.
    """

    def __init__(self, loop, robot, opts, rtol, atol, bounds, need_ref: bool, y0, t0):
        import casadi as ca

        n, N = loop.n, loop.N
        self.loop, self.n, self.N, self.opts = loop, n, N, opts
        self.rtol, self.atol = rtol, atol
        self.need_ref = need_ref
        parts = {"robot": _robot_function(robot, n, y0)}
        rb = parts["robot"][0]
        self.const = lambda t: np.zeros(0)
        if need_ref:
            rf, self.const, how = _reference_function(loop, t0)
            parts["reference"] = (rf, how)
        nref = int(np.size(self.const(t0))) if need_ref else 0
        if not loop.sampled:
            parts["controller"] = _controller_function(loop, y0, t0)
        if loop.dist is not None:
            parts["disturbance"] = _disturbance_function(loop.dist, n, t0)
        self.notes = {k: how for k, (_, how) in parts.items()}
        # callbacks must outlive the functions that call them
        self.keep = [f for f, how in parts.values() if how == "callback"]
        self.nref = nref
        X = ca.MX if self.keep else ca.SX
        s = X.sym("s")
        y = X.sym("y", N)
        self.np_ = 4 * n + 2 + nref
        p = X.sym("p", self.np_)
        u_hold, stuck, fslide, direc = p[:n], p[n : 2 * n], p[2 * n : 3 * n], p[3 * n : 4 * n]
        t_a, L, cref = p[4 * n], p[4 * n + 1], p[4 * n + 2 :]
        t = t_a + L * s
        q, qd = y[:n], y[n : 2 * n]

        def dm(a):
            return ca.DM(np.asarray(a, float))

        def bank_out(bank, x, v):
            return (dm(bank.C) @ x + dm(bank.D) * v) if bank.n_states else dm(bank.D) * v

        xa, xp, xv = y[loop.sa], y[loop.sp], y[loop.sv]
        qm, qdm = bank_out(loop.psen, xp, q), bank_out(loop.vsen, xv, qd)
        ref = parts["reference"][0](t, cref) if need_ref else None
        if loop.sampled:
            u, dxc = u_hold, X(0, 1)
        else:
            u, dxc = parts["controller"][0](t, y[loop.sc], qm, qdm, *ref)
        tau = bank_out(loop.act, xa, u)
        if loop.tlim is not None:
            lim = dm(loop.tlim)
            tau = ca.fmin(ca.fmax(tau, -lim), lim)
        if loop.dist is not None:
            tau = tau + parts["disturbance"][0](t)
        M, bias = rb(q, qd)
        free = 1 - stuck
        G = M @ ca.diag(free) + ca.diag(stuck)
        w = ca.solve(G, tau - bias - free * fslide)
        qdd = free * w
        fric = stuck * w + free * fslide
        rates = [free * qd, qdd]
        for bank, x, v in ((loop.act, xa, u), (loop.psen, xp, q), (loop.vsen, xv, qd)):
            if bank.n_states:
                rates.append(dm(bank.A) @ x + dm(bank.B) @ v)
        if loop.nc:
            rates.append(dxc)
        ode = L * ca.vertcat(*rates)
        levels = dm(loop.levels)
        q_bound, qd_bound, error_bound = bounds
        div = ca.fmin(q_bound - ca.mmax(ca.fabs(q)), (qd_bound - ca.mmax(ca.fabs(qd))) * q_bound / qd_bound)
        if error_bound is not None:
            div = ca.fmin(div, (error_bound - ca.mmax(ca.fabs(ref[0] - q))) * q_bound / error_bound)
        zero = ca.vertcat(direc * qd, levels - fric, levels + fric, div)
        self.dae = {"t": s, "x": y, "p": p, "ode": ode}
        self.indicators = ca.Function("zero", [s, y, p], [zero])
        refs = [ref[0], ref[1]] if need_ref else []
        self.signals_fn = ca.Function("signals", [s, y, p], [u, tau, qm, qdm, fric, *refs])
        self._integrators: dict[int, object] = {}
        self._maps: dict[int, object] = {}
        self.counts = {"nsteps": 0, "nfevals": 0, "njevals": 0, "nlinsetups": 0, "calls": 0}

    def integrator(self, m: int):
        """CVODES over s in [0, 1] with outputs at k/m, k = 1..m."""
        F = self._integrators.get(m)
        if F is None:
            import casadi as ca

            o = self.opts
            F = ca.integrator(
                f"piece{m}",
                "cvodes",
                self.dae,
                0.0,
                [k / m for k in range(1, m + 1)],
                {
                    "abstol": self.atol * o.tolerance_factor,
                    "reltol": self.rtol * o.tolerance_factor,
                    "max_num_steps": o.max_num_steps,
                    "disable_internal_warnings": True,
                },
            )
            self._integrators[m] = F
        return F

    def signals(self, t: np.ndarray, Y: np.ndarray, P: np.ndarray) -> list[np.ndarray]:
        """The recorded signals (rows: u, tau, q_meas, qd_meas, ref, ref_qd, friction, stuck) at times
        ``t`` for states ``Y`` (N, k) and piece parameters ``P`` (np, k)."""
        n = self.n
        P = P.copy()
        P[4 * n], P[4 * n + 1] = t, 1.0  # s = 0: t = t_a
        out = [np.array(o) for o in self.signals_fn.map(Y.shape[1])(np.zeros((1, Y.shape[1])), Y, P)]
        if not self.need_ref:
            r = [self.loop.desired(float(tt)) for tt in t]
            out += [
                np.array([x[0] for x in r]).T.reshape(n, -1),
                np.array([x[1] for x in r]).T.reshape(n, -1),
            ]
        u, tau, qm, qdm, f, r0, r1 = out
        return [u, tau, qm, qdm, r0, r1, f, P[n : 2 * n] > 0.5]

    def params(self, t_a: float, L: float) -> np.ndarray:
        """Piece parameters ``p`` for the piece ``[t_a, t_a + L]`` in the loop's current mode."""
        lp = self.loop
        c = self.const(t_a + 0.5 * L) if self.need_ref else np.zeros(0)
        return np.concatenate(
            [lp.u_hold, lp.stuck.astype(float), lp.sliding_friction, lp.mode.astype(float), [t_a, L], c]
        )

    def run(self, m: int, y0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """States at the m grid points of the piece, (N, m); a stuck joint exactly where it stuck."""
        F = self.integrator(m)
        xf = np.array(F(x0=y0, p=p)["xf"]).reshape(self.N, m)
        n = self.n
        stuck = np.flatnonzero(p[n : 2 * n] > 0.5)
        if stuck.size:  # its derivatives are zero; CVODES's corrector leaves round-off of 1e-27 or so
            xf[stuck] = y0[stuck, None]
            xf[n + stuck] = 0.0
        st = F.stats()
        for k in ("nsteps", "nfevals", "njevals", "nlinsetups"):
            self.counts[k] += int(st.get(k, 0) or 0)
        self.counts["calls"] += 1
        return xf

    def zero(self, s: np.ndarray, Y: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The event indicators (rows: zero velocity, breakaway +, breakaway -, divergence) at ``s``."""
        f = self._maps.get(Y.shape[1])
        if f is None:
            f = self._maps[Y.shape[1]] = self.indicators.map(Y.shape[1])
        return np.array(f(s.reshape(1, -1), Y, p))
