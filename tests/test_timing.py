"""The timing loop of `quadmppi timing` (experiments.timing.time_steps): back to back, or paced
on the control period as a real-time loop runs the controller."""
import time
from types import SimpleNamespace

import numpy as np

import quadmppi as qm
from quadmppi.experiments.timing import time_steps


class _Recording:
    """The SE(3) controller with a control period of its own, recording when each step starts;
    step `slow` sleeps `stall` seconds (an overrun, injected)."""

    def __init__(self, period: float, slow: int = -1, stall: float = 0.0):
        self._inner = qm.SE3Controller()
        self.vehicle = self._inner.vehicle
        self.config = SimpleNamespace(control_period=period)
        self.starts: list[float] = []
        self._slow, self._stall = slow, stall

    def reset(self, state, t):
        self._inner.reset(state, t)

    def step(self, t, state, trajectory):
        self.starts.append(time.monotonic())
        if len(self.starts) - 1 == self._slow:
            time.sleep(self._stall)
        return self._inner.step(t, state, trajectory)


def test_a_paced_loop_starts_each_step_a_period_after_the_last():
    period, n = 0.02, 8
    ctrl = _Recording(period)
    ms = time_steps(ctrl, qm.trajectories.get("circle"), iterations=n - 2, warmup=2, paced=True)
    assert ms.shape == (n - 2,) and np.all(ms > 0.0)
    gaps = np.diff(ctrl.starts)
    # step i waits for tick i + 1 (time.sleep never returns early): the starts span at least
    # n − 1 periods less the first step's lateness on its tick, which is under a period here
    assert ctrl.starts[-1] - ctrl.starts[0] >= (n - 2) * period
    assert np.median(gaps) >= 0.9 * period  # (back to back, these steps follow each other in ~1 ms)


def test_a_paced_loop_after_an_overrun_starts_at_once_then_keeps_the_period():
    period = 0.02
    ctrl = _Recording(period, slow=3, stall=4 * period)
    time_steps(ctrl, qm.trajectories.get("circle"), iterations=4, warmup=2, paced=True)
    gaps = np.diff(ctrl.starts)
    assert gaps[3] >= 4 * period  # the overrun itself
    # the step after it is not followed by a burst of late ones: its successor waits a period
    assert gaps[4] >= 0.9 * period
