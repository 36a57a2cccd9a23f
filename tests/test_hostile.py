"""Hostile input to every controller's `step` (issue #13, item 3): NaN / inf entries, zero and
non-unit quaternions, 1e6 m, upside down, 100 rad/s, a reference that gives NaN. In `safe_mode`
the command is always finite and within the vehicle's limits and its `status` says what flew;
without it, invalid input is a ValueError naming the field. `FlightLog` counts the statuses."""
import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import quadmppi as qm
from quadmppi.command import (DEADLINE, FALLBACK, INVALID_REFERENCE, INVALID_STATE, OK, REPAIRED, STATUSES,
                              Command, screen_state, worse)
from quadmppi.mppi.kernels import COST_CAP, adapt_temperature, softmin_weights
from quadmppi.sim.flight import STATUS_CODES, FlightLog

VEH = qm.VehicleParams.paper_sim()
TRAJ = qm.trajectories.get("circle")
X0 = TRAJ.sample(np.zeros(1)).state[0].copy()
STILL = np.concatenate([X0[0:3], [1.0, 0.0, 0.0, 0.0], np.zeros(6)])  # at the start, level, at rest
NAMES = ("mppi", "se3", "mpc")
_BUILT: dict = {}


def controller(name: str, safe: bool = True):
    """One controller per (name, safe_mode) for the module, reset at the circle's start."""
    if (name, safe) not in _BUILT:
        if name == "mppi":
            c = qm.MPPIController(VEH, qm.MPPIConfig().replace(K=64, N=8), safe_mode=safe)
        elif name == "se3":
            c = qm.SE3Controller(VEH, safe_mode=safe)
        else:
            c = qm.MPCController(VEH, safe_mode=safe)
        _BUILT[name, safe] = c
    c = _BUILT[name, safe]
    c.reset(X0.copy(), 0.0)
    return c


def assert_within_limits(cmd: Command, veh: qm.VehicleParams = VEH) -> None:
    u = cmd.as_array()
    assert np.all(np.isfinite(u)), u
    assert veh.thrust_min <= cmd.thrust <= veh.thrust_max, cmd.thrust
    assert np.all(np.abs(cmd.body_rates[:2]) <= veh.omega_xy_max), cmd.body_rates
    assert abs(cmd.body_rates[2]) <= veh.omega_z_max, cmd.body_rates
    assert cmd.status in STATUSES


def _with(**entries) -> np.ndarray:
    """X0 with entries changed, e.g. _with(p=[nan, 0, 0])."""
    x = X0.copy()
    slots = {"p": slice(0, 3), "q": slice(3, 7), "v": slice(7, 10), "w": slice(10, 13)}
    for k, v in entries.items():
        x[slots[k]] = v
    return x


# (case, state, status in safe_mode, what the ValueError without safe_mode says or None: a valid state)
CASES = [
    ("nan position", _with(p=[np.nan, 0.0, 1.0]), INVALID_STATE, "state: contains NaN or inf"),
    ("inf velocity", _with(v=[0.0, np.inf, 0.0]), INVALID_STATE, "state: contains NaN or inf"),
    ("-inf rates", _with(w=[0.0, 0.0, -np.inf]), INVALID_STATE, "state: contains NaN or inf"),
    ("nan quaternion", _with(q=[np.nan, 0.0, 0.0, 0.0]), INVALID_STATE, "state: contains NaN or inf"),
    ("zero quaternion", _with(q=[0.0, 0.0, 0.0, 0.0]), INVALID_STATE, "state: quaternion norm 0"),
    ("tiny quaternion", _with(q=[1e-9, 0.0, 0.0, 0.0]), INVALID_STATE, "state: quaternion norm"),
    ("non-unit quaternion", _with(q=[1.7, 0.2, -0.1, 0.3]), REPAIRED, "state: quaternion norm 1.7"),
    ("huge quaternion", _with(q=[1e200, 1e200, 0.0, 0.0]), REPAIRED, "state: quaternion norm"),
    ("largest quaternion", _with(q=[1.7e308, -1.7e308, 0.0, 1.7e308]), REPAIRED, "state: quaternion norm inf"),
    ("position 1e6 m", _with(p=[1e6, -1e6, 1e6]), OK, None),
    ("upside down", _with(q=[0.0, 1.0, 0.0, 0.0]), OK, None),
    ("rates 100 rad/s", _with(w=[100.0, -100.0, 100.0]), OK, None),
    ("12 entries", X0[:12].copy(), INVALID_STATE, r"state: shape \(12,\)"),
    ("not numbers", ["a"] * 13, INVALID_STATE, "state: list is not 13 numbers"),
]
IDS = [c[0] for c in CASES]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("case, x, status, message", CASES, ids=IDS)
def test_safe_mode_flies_a_hostile_state_within_limits_and_says_so(name, case, x, status, message):
    ctrl = controller(name)
    ctrl.step(0.0, X0, TRAJ)
    cmd = ctrl.step(0.01, x, TRAJ)
    assert_within_limits(cmd)
    if name == "mpc" and status == OK:  # a QP the wild state makes unsolvable flies the SE(3) loop
        assert cmd.status in (OK, FALLBACK)
    else:
        assert cmd.status == status
    assert_within_limits(ctrl.step(0.02, X0, TRAJ))  # and the next, ordinary, step flies on


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("case, x, status, message", CASES, ids=IDS)
def test_without_safe_mode_invalid_input_is_a_value_error_naming_the_field(name, case, x, status, message):
    ctrl = controller(name, safe=False)
    if message is None:
        assert_within_limits(ctrl.step(0.0, x, TRAJ))
        return
    with pytest.raises(ValueError, match=message):
        ctrl.step(0.0, x, TRAJ)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("t", [math.nan, math.inf, "soon"])
def test_a_non_finite_time_is_an_invalid_state_or_a_value_error(name, t):
    cmd = controller(name).step(t, X0, TRAJ)
    assert_within_limits(cmd)
    assert cmd.status == INVALID_STATE
    with pytest.raises(ValueError, match="t = .*: must be a finite time in s"):
        controller(name, safe=False).step(t, X0, TRAJ)


def test_mppi_without_a_state_flies_its_last_plan_while_it_lasts_then_hover():
    ctrl = controller("mppi")
    for k in range(5):
        ctrl.step(0.01 * k, TRAJ.sample(np.array([0.01 * k])).state[0], TRAJ)
    plan = ctrl.planned(0.05, X0)
    bad = _with(p=[np.nan, 0.0, 0.0])
    lost = ctrl.step(0.05, bad, TRAJ)
    assert lost.status == INVALID_STATE and lost.thrust == pytest.approx(plan.thrust, rel=0.05)
    horizon = ctrl.config.N * ctrl.config.dt
    late = ctrl.step(0.05 + horizon + 0.01, bad, TRAJ)  # the plan has run out: hover, zero rates
    assert late.status == INVALID_STATE and late.thrust == pytest.approx(VEH.hover_thrust)
    assert np.all(late.body_rates == 0.0)


# ------------------------------------------------------------------ references that give NaN


class NaNWindow:
    """`base`, but NaN in every column at times in [t0, t1) (a reference that breaks for a while)."""

    def __init__(self, base, t0: float, t1: float) -> None:
        self.base, self.t0, self.t1 = base, t0, t1
        self.name, self.period = "nan_window", base.period

    def sample(self, times, **kw):
        s = self.base.sample(times, **kw)
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        bad = (t >= self.t0) & (t < self.t1)
        out = {}
        for f in dataclasses.fields(s):
            a = np.array(getattr(s, f.name), dtype=np.float64)
            if f.name != "t":
                a[bad] = np.nan
            out[f.name] = a
        return dataclasses.replace(s, **out)


class Raising:
    name, period = "raising", 1.0

    def sample(self, times, **kw):
        raise RuntimeError("the reference server is down")


@pytest.mark.parametrize("name", NAMES)
def test_a_nan_reference_gives_the_hold_fallback_or_a_value_error(name):
    nan = NaNWindow(TRAJ, 0.0, math.inf)
    ctrl = controller(name)
    statuses = []
    for k in range(60):  # 0.6 s: MPPI's plan (0.4 s) runs out and its hold takes over
        cmd = ctrl.step(0.01 * k, STILL, nan)
        assert_within_limits(cmd)
        statuses.append(cmd.status)
    assert set(statuses) == {INVALID_REFERENCE}
    assert abs(cmd.thrust - VEH.hover_thrust) < 2.0 and np.all(np.abs(cmd.body_rates) < 0.5)  # holds level
    cmd = ctrl.step(0.6, X0, TRAJ)  # the reference is back
    assert_within_limits(cmd)
    assert cmd.status == OK
    assert controller(name).step(0.0, X0, Raising()).status == INVALID_REFERENCE
    with pytest.raises(ValueError, match=r"reference: (p|state) at t = 0\.0\d* s is \[nan"):
        controller(name, safe=False).step(0.0, X0, nan)


@pytest.mark.parametrize("name", ["se3", "mppi"])
def test_a_flight_whose_reference_turns_nan_mid_flight_completes_and_counts_those_steps(name, tmp_path):
    t0, t1 = 0.3, 0.5
    log = qm.sim.fly(controller(name), NaNWindow(TRAJ, t0, t1), loops=0.3)
    assert len(log) == 227 and not log.diverged
    assert np.all(np.isfinite(log.command))
    assert np.all(log.command[:, 0] <= VEH.thrust_max) and np.all(log.command[:, 0] >= VEH.thrust_min)
    counts = log.status_counts()
    inside = int(np.count_nonzero((log.t >= t0 - 1e-9) & (log.t < t1 - 1e-9)))
    lost = counts[INVALID_REFERENCE]
    if name == "se3":
        assert lost == inside
    else:  # MPPI: also the steps whose horizon reaches into the window
        assert inside <= lost <= inside + int(round(controller(name).config.horizon / 0.01)) + 1
    assert counts[OK] == len(log) - lost and sum(counts.values()) == len(log)
    # the hold brakes while the reference is lost (the circle flies on at up to 8.5 m/s); then it catches up
    err = log.position_error[log.t > t1]
    assert err.max() < 1.5 and err[-10:].max() < 0.3 * err.max()
    back = FlightLog.load(log.save(tmp_path / "log.npz"))
    assert back == log and back.status_counts() == counts


# ------------------------------------------------------------------ generated hostile states

WILD = [0.0, -0.0, 1e6, -1e6, 1e300, -1e300, 1e-300, 100.0, -100.0]  # finite: a valid, if wild, state
FINITE = st.one_of(st.sampled_from(WILD), st.floats(allow_nan=False, allow_infinity=False), st.floats(-10.0, 10.0))
ENTRY = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf]), FINITE, st.floats())  # NaN / inf too


def vec(n: int):
    """n entries: mostly finite (wild or ordinary), a quarter of the time with NaN / inf among them."""
    return st.one_of(st.lists(FINITE, min_size=n, max_size=n), st.lists(FINITE, min_size=n, max_size=n),
                     st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n), st.lists(ENTRY, min_size=n, max_size=n))


QUAT = st.one_of(st.just([0.0, 0.0, 0.0, 0.0]), st.just([0.0, 1.0, 0.0, 0.0]),
                 st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4), vec(4))


STATES = st.builds(lambda p, q, v, w: np.array([*p, *q, *v, *w], dtype=np.float64), vec(3), QUAT, vec(3), vec(3))


def expected_status(x: np.ndarray) -> str:
    """What `screen_state` should make of x (computed here independently)."""
    if not np.all(np.isfinite(x)):
        return INVALID_STATE
    q = x[3:7]
    m = np.max(np.abs(q))
    n = 0.0 if m == 0.0 else float(m) * math.sqrt(float(np.sum((q / m) ** 2)))  # (inf past the largest float)
    if n < 1e-6:
        return INVALID_STATE
    return OK if abs(n - 1.0) <= 1e-3 else REPAIRED


_CLOCK = itertools.count(1)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(x=STATES)
def test_generated_hostile_states_never_give_a_nan_or_out_of_limit_command(name, x):
    ctrl = _BUILT.get((name, True)) or controller(name)  # one controller takes the whole stream
    with np.errstate(all="ignore"):
        cmd = ctrl.step(0.01 * next(_CLOCK), x, TRAJ)
    assert_within_limits(cmd)
    want = expected_status(x)
    if want == INVALID_STATE:
        assert cmd.status == INVALID_STATE
    else:  # a wild but valid state may overflow the controller's own arithmetic: its fallback
        assert cmd.status in (want, FALLBACK)


# ------------------------------------------------------------------ rollout costs that are NaN


def test_nan_rollout_costs_count_as_the_cap():
    costs = np.array([1.0, np.nan, 2.0, np.inf, 3.0])
    w = np.empty(5)
    ess = softmin_weights(costs, np.zeros(5), 1.0, w)
    assert w[1] == 0.0 and w[3] == 0.0 and math.isclose(w.sum(), 1.0) and np.isfinite(ess)
    capped = np.where(np.isfinite(costs), costs, COST_CAP)
    w2 = np.empty(5)
    softmin_weights(capped, np.zeros(5), 1.0, w2)
    np.testing.assert_array_equal(w, w2)  # NaN weighs exactly as the cap
    w[:] = 0.0
    softmin_weights(np.full(5, np.nan), np.zeros(5), 1.0, w)  # all NaN: finite, uniform weights
    np.testing.assert_allclose(w, 0.2)
    lam, ess = adapt_temperature(np.array([np.nan, 1.0, 5.0, np.nan]), np.zeros(4), 1.0, 2.0, 0.1, 10.0, w[:4])
    assert np.all(np.isfinite(w[:4])) and w[0] == 0.0 and w[3] == 0.0 and np.isfinite(lam)


def test_mppi_rollouts_that_overflow_cost_the_cap_and_the_command_is_finite():
    ctrl = controller("mppi")
    cmd = ctrl.step(0.0, _with(v=[1e300, -1e300, 1e300]), TRAJ)
    assert_within_limits(cmd)
    costs = ctrl.costs
    assert np.all(costs <= COST_CAP) and np.count_nonzero(costs == COST_CAP) > 0


# ------------------------------------------------------------------ the log's status column


def _log(status) -> FlightLog:
    n = len(status)
    return FlightLog(t=np.arange(n) * 0.01, state=np.tile(X0, (n, 1)), reference=np.tile(X0, (n, 1)),
                     command=np.zeros((n, 4)), compute_time=np.zeros(n), trajectory="t", controller="c", loops=1,
                     period=1.0, diverged=False, wall_time=1.0, collisions=0, status=status)


def test_the_log_counts_statuses_and_round_trips(tmp_path):
    codes = [STATUS_CODES[s] for s in (OK, OK, DEADLINE, INVALID_STATE, INVALID_REFERENCE, REPAIRED, FALLBACK, OK)]
    log = _log(np.array(codes, dtype=float))
    assert log.status_counts() == {OK: 3, REPAIRED: 1, DEADLINE: 1, FALLBACK: 1, INVALID_REFERENCE: 1,
                                   INVALID_STATE: 1}
    assert list(STATUS_CODES) == list(STATUSES) and STATUS_CODES[OK] == 0
    back = FlightLog.load(log.save(tmp_path / "log.npz"))
    assert back == log and back.status_counts() == log.status_counts()
    assert log.since(0.05).status_counts()[FALLBACK] == 1
    with np.load(tmp_path / "log.npz") as z:  # a log written before the column existed: all ok
        np.savez(tmp_path / "old.npz", **{k: z[k] for k in z.files if k != "status"})
    old = FlightLog.load(tmp_path / "old.npz")
    assert old.status_counts()[OK] == len(old) == len(log)


@pytest.mark.parametrize("q", [[1.7, 0.2, -0.1, 0.3], [1e-5, 0.0, 0.0, 0.0], [1.7e308, -1.7e308, 0.0, 1.7e308]])
def test_a_non_unit_quaternion_is_normalised_in_safe_mode(q):
    x, status = screen_state(_with(q=q), True)
    assert status == REPAIRED and np.linalg.norm(x[3:7]) == pytest.approx(1.0)
    np.testing.assert_allclose(x[3:7], np.array(q) / np.max(np.abs(q)) / np.linalg.norm(np.array(q) / np.max(np.abs(q))))
    np.testing.assert_array_equal(x[[0, 1, 2, 7, 8, 9, 10, 11, 12]], X0[[0, 1, 2, 7, 8, 9, 10, 11, 12]])


def test_command_status_is_checked_and_defaults_to_ok():
    assert Command(10.0, np.zeros(3)).status == OK
    assert Command(10.0, np.zeros(3)).with_status(DEADLINE).status == DEADLINE
    with pytest.raises(ValueError, match="status = 'bad': must be one of ok, repaired"):
        Command(10.0, np.zeros(3), "bad")
    assert worse(OK, REPAIRED, INVALID_STATE, DEADLINE) == INVALID_STATE


def test_an_unchecked_command_is_the_same_frozen_command():
    """`Command.unchecked` (the MPPI step's, without the status check) makes what `Command` makes."""
    import dataclasses

    rates = np.array([0.1, -0.2, 0.3])
    fast, checked = Command.unchecked(9.0, rates, REPAIRED), Command(9.0, rates, REPAIRED)
    assert type(fast) is Command and vars(fast).keys() == vars(checked).keys()
    assert fast.thrust == checked.thrust == 9.0 and fast.body_rates is rates and fast.status == checked.status
    assert fast.with_status(DEADLINE).status == DEADLINE and fast.status == REPAIRED
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.thrust = 1.0


@pytest.mark.parametrize("scale, expected", [(1.0 + 0.999e-3, OK), (1.0 - 0.999e-3, OK), (1.0 + 1.001e-3, REPAIRED),
                                             (1.0 - 1.001e-3, REPAIRED)])
@pytest.mark.parametrize("safe", [True, False])
def test_the_compiled_state_check_accepts_what_the_general_one_does(scale, expected, safe):
    """`screen_state`'s one-call test of a float64 13-vector (its common case) draws the line at
    |‖q‖ − 1| = 1e-3 as the general path does, and returns a copy, never the caller's array."""
    x = X0.copy()
    x[3:7] = scale * np.array([0.5, 0.5, -0.5, 0.5])
    if expected == REPAIRED and not safe:
        with pytest.raises(ValueError, match="quaternion norm"):
            screen_state(x, safe)
        return
    out, status = screen_state(x, safe)
    assert status == expected and out is not x
    if expected == OK:
        np.testing.assert_array_equal(out, x)
    out[0] += 1.0
    assert x[0] == X0[0]
