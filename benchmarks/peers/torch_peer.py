"""The quadrotor problem on pytorch-mppi (`pytorch_mppi.MPPI`), batched over K in torch.

pytorch-mppi rolls out with a Python loop over the horizon, calling
`dynamics(state (K, nx), u (K, nu), t)` and then `running_cost(next_state, u, t)`, so the
cost of step t sees x_{t+1}, as quadmppi's does (ρ_ref(x_{t+1}, ref_{t+1})). The
input-change term of eq. 16 needs u_{t-1}: the cost keeps the u of its previous call
(u_prev, the input applied last, at t = 0); pytorch-mppi calls it in step order.
"""
from __future__ import annotations

import numpy as np
import torch
from pytorch_mppi import MPPI

from common import reference_window
from problem import Model, torch_ops


class TorchPeer:
    name = "pytorch-mppi"

    def __init__(self, prob, veh, cfg, dtype=torch.float32, compile: bool = False):
        self.dtype = dtype
        self.cfg, self.veh = cfg, veh
        t = self.tensor
        self.model = Model(prob, torch_ops(), t)
        hover = t(prob.hover)
        self.u_prev = hover.clone()
        self._last = None
        self.ref = None
        self.base = None
        self.mppi = MPPI(
            self._dynamics, self._running_cost, nx=13,
            noise_sigma=torch.diag(t(prob.sigma)), num_samples=cfg.K, horizon=cfg.N, device="cpu",
            lambda_=prob.lam, u_min=t(prob.u_min), u_max=t(prob.u_max),
            u_init=hover, U_init=hover.repeat(cfg.N, 1), step_dependent_dynamics=True,
        )
        if compile:
            # pytorch-mppi's own option: torch.compile of dynamics and running cost. dynamic=True
            # makes the step index t symbolic (else one graph per t, past dynamo's recompile limit);
            # the cache is reset so each configuration compiles afresh, inside the warm-up.
            torch._dynamo.reset()
            self.mppi.compile(dynamic=True)

    def tensor(self, a):
        return torch.as_tensor(np.asarray(a), dtype=self.dtype)

    def _dynamics(self, x, u, t):
        return self.model.step(x, u)

    def _running_cost(self, x, u, t):
        prev = self.u_prev if t == 0 else self._last
        self._last = u
        return self.model.tracking_cost(x, self.ref[t + 1]) + self.model.input_cost(u, self.base[t], prev)

    @torch.no_grad()
    def step(self, t, state, trajectory):
        ref, base = reference_window(trajectory, t, self.cfg, self.veh.mass)
        self.ref, self.base = self.tensor(ref), self.tensor(base)
        u = self.mppi.command(self.tensor(state))
        self.u_prev = u.clone()
        return u.numpy().astype(np.float64)


def model_f64(prob):
    return Model(prob, torch_ops(), lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64))


def check(prob):
    """Agreement of this file's float64 model and cost with quadmppi's (common.agreement)."""
    from common import agreement

    m = model_f64(prob)
    T = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731

    def peer_model(x, u):
        x, u = T(x), T(u)
        f, tau, sent = m.feasible_input(x[:, 10:13], u)
        xn = m.rk4_step(x, f, tau)
        return xn.numpy(), f.numpy(), tau.numpy(), sent.numpy()

    def peer_cost(x0, nominal, base, u_prev, ref):
        x, nominal, base, prev, ref = T(x0), T(nominal), T(base), T(u_prev), T(ref)
        s = torch.zeros((), dtype=torch.float64)
        for j in range(nominal.shape[0]):
            u = torch.clamp(nominal[j], T(m.p.u_min), T(m.p.u_max))
            x = m.step(x, u)
            s = s + m.tracking_cost(x, ref[j + 1]) + m.input_cost(u, base[j], prev)
            prev = u
        return float(s)

    return agreement(peer_model, peer_cost)
