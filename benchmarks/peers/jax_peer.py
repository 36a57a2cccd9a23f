"""The quadrotor problem on jax-mppi (`jax_mppi.create` / `jax_mppi.command`), jitted.

jax-mppi scans the horizon per rollout and vmaps over rollouts; its running cost of step t
sees the state *before* the step (x_t) and the action u_t. To give it exactly quadmppi's
cost — Σ_{t=1..N} ρ_ref(x_t, ref_t) + Σ_{t=0..N-1} (‖u_t − b_t‖²_R + ‖u_t − u_{t−1}‖²_RΔ) —
the state carries the last input (nx = 17: x, u_{t−1}), the running cost adds the tracking
term from t = 1 on, and the terminal cost adds ρ_ref(x_N, ref_N).

The dtype is jax's: float32 by default, float64 when the process enabled jax_enable_x64
before importing this module (bench.py sets JAX_ENABLE_X64 for the float64 part).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import jax_mppi
import numpy as np

from common import reference_window
from problem import Model, jax_ops


def _dtype():
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


class JaxPeer:
    name = "jax-mppi"

    def __init__(self, prob, veh, cfg, key: int = 0):
        self.cfg, self.veh = cfg, veh
        dt = _dtype()
        self.dtype = dt
        arr = lambda a: jnp.asarray(np.asarray(a), dtype=dt)  # noqa: E731
        model = Model(prob, jax_ops(), arr)
        N = cfg.N
        hover = arr(prob.hover)
        self.config, self.mstate = jax_mppi.create(
            nx=17, nu=4, noise_sigma=jnp.diag(arr(prob.sigma)), num_samples=cfg.K, horizon=N,
            lambda_=prob.lam, noise_mu=jnp.zeros(4, dt), u_min=arr(prob.u_min), u_max=arr(prob.u_max),
            u_init=hover, U_init=jnp.tile(hover, (N, 1)), step_dependent_dynamics=True,
            key=jax.random.PRNGKey(key),
        )
        config = self.config
        self.model = model

        def iteration(mstate, obs, ref, base):
            running_cost, terminal_cost = self.costs(ref, base)
            return jax_mppi.command(config, mstate, obs, self.dynamics, running_cost, terminal_cost, shift=True)

        self._iteration = jax.jit(iteration)
        self._arr = arr
        self.u_prev = np.asarray(prob.hover, dtype=np.float64)

    def dynamics(self, s, u, t):
        """Augmented state s = (x, u_{t-1}) -> (x_{t+1}, u_t)."""
        return jnp.concatenate([self.model.step(s[:13], u), u])

    def costs(self, ref, base):
        """jax-mppi's (running_cost, terminal_cost) for the reference window (ref, base)."""
        model, N = self.model, self.cfg.N

        def running_cost(s, u, t):
            track = jnp.where(t > 0, model.tracking_cost(s[:13], ref[t]), 0.0)
            return track + model.input_cost(u, base[t], s[13:17])

        def terminal_cost(s, u_last):
            return model.tracking_cost(s[:13], ref[N])

        return running_cost, terminal_cost

    def rollout_cost(self, x0, u_prev, actions, ref, base):
        """The cost jax-mppi's own rollout code gives one input sequence (no noise terms)."""
        from jax_mppi.mppi import _compute_rollout_costs

        running_cost, terminal_cost = self.costs(self._arr(ref), self._arr(base))
        obs = self._arr(np.concatenate([x0, u_prev]))
        return float(_compute_rollout_costs(self.config, obs, self._arr(actions)[None], self.dynamics,
                                            running_cost, terminal_cost)[0])

    def step(self, t, state, trajectory):
        ref, base = reference_window(trajectory, t, self.cfg, self.veh.mass)
        obs = self._arr(np.concatenate([state, self.u_prev]))
        u, self.mstate = self._iteration(self.mstate, obs, self._arr(ref), self._arr(base))
        u = np.asarray(u, dtype=np.float64)  # waits for the result
        self.u_prev = u
        return u


def check(prob, veh, cfg):
    """Agreement of this file's model and cost (float64: needs jax_enable_x64) with quadmppi's.

    The rollout cost is computed by jax-mppi's own rollout code (`_compute_rollout_costs`,
    the scan + vmap that `command` runs) on the un-perturbed sequence, so the augmented
    state and the running/terminal split are checked too.
    """
    from common import agreement

    if not jax.config.jax_enable_x64:
        raise RuntimeError("the agreement check needs float64: enable jax_enable_x64")
    peer = JaxPeer(prob, veh, cfg)
    m = peer.model
    arr = peer._arr

    @jax.jit
    def model_batch(x, u):
        f, tau, sent = jax.vmap(lambda xi, ui: m.feasible_input(xi[10:13], ui))(x, u)
        xn = jax.vmap(m.rk4_step)(x, f, tau)
        return xn, f, tau, sent

    def peer_model(x, u):
        return tuple(np.asarray(a) for a in model_batch(arr(x), arr(u)))

    def peer_cost(x0, nominal, base, u_prev, ref):
        return peer.rollout_cost(x0, u_prev, np.clip(nominal, prob.u_min, prob.u_max), ref, base)

    return agreement(peer_model, peer_cost)
