"""IPOPT through CasADi on an NLP whose values and exact derivatives are computed in numpy.

The one module of the synthesis layer that imports CasADi: the problems build a
:class:`~servosynth.synthesis.nlp.GainNLP` (or any :class:`~servosynth.synthesis.nlp.NumpyNLP`)
without it and import this module only when they solve. CasADi's own AD would differentiate
through a Kronecker-sized linear solve for the Lyapunov costs; here the problem object supplies
``f``, ``g``, their gradients/Jacobians and the Hessian of the Lagrangian (exact, from adjoint Stein
equations and the requirement blocks), and CasADi passes them to IPOPT unchanged (``grad_f``,
``jac_g`` and ``hess_lag`` solver options). The solver is built once per problem and reused for
every start (a warm start passes the previous multipliers).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from servosynth.synthesis.nlp import NumpyNLP


def _dense(n, m):
    return ca.Sparsity.dense(n, m)


class _Cb(ca.Callback):
    """One numpy function as a CasADi function (no derivatives: the solver gets them separately)."""

    def __init__(self, name, fn, sp_in, sp_out, errors: list):
        ca.Callback.__init__(self)
        self._fn, self._in, self._out, self._errors = fn, sp_in, sp_out, errors
        self.construct(name, {})

    def get_n_in(self):
        return len(self._in)

    def get_n_out(self):
        return len(self._out)

    def get_sparsity_in(self, i):
        return self._in[i]

    def get_sparsity_out(self, i):
        return self._out[i]

    def eval(self, arg):
        try:
            return self._fn(*[np.asarray(a.full()) for a in arg])
        except Exception as exc:  # IPOPT would only see "invalid number": keep the bug for solve()
            self._errors.append(exc)
            raise


@dataclass(frozen=True)
class IpoptRun:
    """One IPOPT solve: point, multipliers and IPOPT's own verdict."""

    x: np.ndarray
    f: float
    g: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    status: str
    success: bool
    iterations: int
    stats: dict = field(repr=False, default_factory=dict)


class IpoptDriver:
    """IPOPT on a :class:`NumpyNLP`, built once; :meth:`solve` per start.

    Parameters
    ----------
    nlp : NumpyNLP
    options : dict
        IPOPT options (without the ``ipopt.`` prefix), e.g. ``{"tol": 1e-10, "max_iter": 300}``.
    """

    def __init__(self, nlp: NumpyNLP, options: dict | None = None):
        self.nlp = nlp
        n, m = nlp.n_x, nlp.n_g
        x, p = _dense(n, 1), _dense(0, 1)
        lam_f, lam_g = _dense(1, 1), _dense(m, 1)
        triu = ca.Sparsity.upper(n)

        def col(v, k):
            return np.asarray(v, float).reshape(k, 1)

        def hess(xv, pv, sigma, lam):
            H = nlp.hess_lag(xv.ravel(), float(sigma.item()), lam.ravel())
            return [ca.DM(ca.triu(ca.DM(H)))]

        self._errors: list[Exception] = []
        err = self._errors
        cbs = {
            "f": _Cb("nlp_f_cb", lambda xv, pv: [nlp.f(xv.ravel())], [x, p], [_dense(1, 1)], err),
            "g": _Cb("nlp_g_cb", lambda xv, pv: [col(nlp.g(xv.ravel()), m)], [x, p], [_dense(m, 1)], err),
            "grad_f": _Cb(
                "nlp_grad_f_cb",
                lambda xv, pv: [nlp.f(xv.ravel()), col(nlp.grad_f(xv.ravel()), n)],
                [x, p],
                [_dense(1, 1), x],
                err,
            ),
            "jac_g": _Cb(
                "nlp_jac_g_cb",
                lambda xv, pv: [col(nlp.g(xv.ravel()), m), np.asarray(nlp.jac_g(xv.ravel())).reshape(m, n)],
                [x, p],
                [_dense(m, 1), _dense(m, n)],
                err,
            ),
            "hess_lag": _Cb("nlp_hess_l_cb", hess, [x, p, lam_f, lam_g], [triu], err),
        }
        self._callbacks = cbs  # the solver calls back into these: keep them alive
        X = ca.MX.sym("x", n)
        P = ca.MX.sym("p", 0)
        opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "show_eval_warnings": False,
            # no parameters, and IPOPT's own multipliers are kept: nothing for CasADi to differentiate
            "calc_lam_p": False,
            "no_nlp_grad": True,
            "grad_f": ca.Function("grad_f", [X, P], cbs["grad_f"](X, P)),
            "jac_g": ca.Function("jac_g", [X, P], cbs["jac_g"](X, P)),
            "hess_lag": self._hess_function(cbs["hess_lag"], n, m),
        }
        opts.update({f"ipopt.{k}": v for k, v in (options or {}).items()})
        nlp_dict = {"x": X, "p": P, "f": cbs["f"](X, P), "g": cbs["g"](X, P)}
        self.solver = ca.nlpsol("numpy_nlp", "ipopt", nlp_dict, opts)

    @staticmethod
    def _hess_function(cb, n, m):
        X, P = ca.MX.sym("x", n), ca.MX.sym("p", 0)
        lf, lg = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", m)
        return ca.Function("hess_lag", [X, P, lf, lg], [cb(X, P, lf, lg)])

    def solve(
        self, x0, *, lbx=-np.inf, ubx=np.inf, lbg=-np.inf, ubg=0.0, lam_g0=None, lam_x0=None
    ) -> IpoptRun:
        args = {"x0": x0, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
        if lam_x0 is not None:
            args["lam_x0"] = lam_x0
        self._errors.clear()
        try:
            sol = self.solver(**args)
        finally:
            if self._errors:
                raise self._errors[0]
        st = self.solver.stats()
        return IpoptRun(
            x=np.asarray(sol["x"]).ravel(),
            f=float(sol["f"]),
            g=np.asarray(sol["g"]).ravel(),
            lam_g=np.asarray(sol["lam_g"]).ravel(),
            lam_x=np.asarray(sol["lam_x"]).ravel(),
            status=str(st["return_status"]),
            success=bool(st["success"]),
            iterations=int(st["iter_count"]),
            stats={k: v for k, v in st.items() if isinstance(v, int | float | str | bool)},
        )
