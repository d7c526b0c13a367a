"""A one-line progress display of a CasADi NLP solve on stderr (iteration, objective,
constraint violation), updated in place; silent while ``active`` is False."""

from __future__ import annotations

import sys
import time

import casadi as ca
import numpy as np


class Progress(ca.Callback):
    """CasADi ``iteration_callback``: called by IPOPT once per iteration with the iterate.

    The constraint violation shown is ``max(lbg − g, g − ubg, 0)`` over all rows (the
    problem's own units: rad, rad/s, m)."""

    def __init__(self, n_x: int, n_g: int, n_p: int, label: str = "qpik optimize"):
        ca.Callback.__init__(self)
        self.n_x, self.n_g, self.n_p, self.label = n_x, n_g, n_p, label
        self.active = False
        self.lbg = np.zeros(n_g)
        self.ubg = np.zeros(n_g)
        self.iteration = 0
        self.t0 = time.perf_counter()
        self.construct("progress", {})

    def start(self, lbg: np.ndarray, ubg: np.ndarray, active: bool, label: str) -> None:
        self.lbg, self.ubg, self.active, self.label = lbg, ubg, active, label
        self.iteration = 0
        self.t0 = time.perf_counter()

    def finish(self) -> None:
        if self.active and self.iteration:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        name = ca.nlpsol_out(i)
        size = {"f": 1, "x": self.n_x, "lam_x": self.n_x, "g": self.n_g, "lam_g": self.n_g, "lam_p": self.n_p}[name]
        return ca.Sparsity.dense(size, 1)

    def eval(self, arg):
        self.iteration += 1
        if self.active:
            g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
            viol = float(np.max(np.concatenate([[0.0], self.lbg - g, g - self.ubg])))
            f = float(arg[ca.nlpsol_out().index("f")])
            sys.stderr.write(f"\r{self.label}: iteration {self.iteration:4d}  objective {f:11.4e}  "
                             f"constraint violation {viol:9.2e}  {time.perf_counter() - self.t0:6.2f} s ")
            sys.stderr.flush()
        return [0]
