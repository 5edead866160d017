"""State prediction over the delay between a measurement and the effect of a command.

Over an autopilot the position loop sees the vehicle late and acts on it late: the odometry
sample is some tens of ms old when the loop runs (link, estimator, graph), and the acceleration
it commands follows after the autopilot's attitude loop has turned the vehicle (its input
shaping, ArduPilot ``ATC_INPUT_TC``). The adaptive position loop, which has an integral-like
network on its sliding variable, loses its phase margin to that delay: on ArduPilot SITL an
extra 30 ms turned a 1.3 cm circle into a 38 cm oscillation (docs/mavlink.md).

:class:`StatePredictor` is the textbook cure for a known dead time (a Smith-predictor form on
the double integrator, as in model-predictive and PX4 estimator output prediction): the loop is
run on the state *predicted* for the moment its command takes effect, and on the reference at
that moment. The prediction integrates the accelerations the vehicle is carrying out meanwhile:
those commanded ``lag_s`` before each instant, the commands still "in flight", which are all
known. Commands are piecewise constant between their issue times, so the integration is exact
per piece (no step size). World frame, SI: positions [m], velocities [m/s], accelerations
[m/s^2], times [s] on one clock.

Model: the vehicle's acceleration at time t is the acceleration commanded at ``t - lag_s``
(a dead time; a slower, first-order inner loop is approximated by its delay). Errors of the
model stay inside the loop's feedback: the prediction starts from each new measurement.
"""

import bisect
import collections
import math

import numpy as np

from quad_fntsmc.errors import ConfigError

HISTORY = 256
"""Commands kept (at 50-500 Hz, 0.5-5 s: past any horizon in use)."""
_ZERO = np.zeros(3)


class StatePredictor:
    """Position and velocity carried from a measurement to a later time.

    Args:
        lag_s: dead time [s] from a command's issue to the acceleration following it.
        max_horizon_s: a prediction reaches at most this far past the measurement [s] (a
            stalled input is not extrapolated into the far future).
    """

    def __init__(self, lag_s, max_horizon_s=0.3):
        for name, value in (('lag_s', lag_s), ('max_horizon_s', max_horizon_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                msg = f'{name}: {value!r} must be a finite number >= 0 [s]'
                raise ConfigError(msg)
        self.lag_s = float(lag_s)
        self.max_horizon_s = float(max_horizon_s)
        self._t = collections.deque(maxlen=HISTORY)
        self._a = collections.deque(maxlen=HISTORY)

    def reset(self):
        """Forget the commands (a new flight, a failsafe that flew something else)."""
        self._t.clear()
        self._a.clear()

    def record(self, t_issue, accel):
        """The command issued at ``t_issue`` [s] asks for the world acceleration ``accel``
        [m/s^2] (3,). Times must not go back; a command that does (a clock reset) clears the
        history first. Non-finite accelerations are refused (ValueError), nothing recorded."""
        a = np.array(accel, dtype=np.float64).reshape(3)
        if not (math.isfinite(t_issue) and np.all(np.isfinite(a))):
            msg = f'record: non-finite time or acceleration ({t_issue!r}, {a.tolist()})'
            raise ValueError(msg)
        if self._t and t_issue < self._t[-1]:
            self.reset()
        self._t.append(float(t_issue))
        self._a.append(a)

    def horizon(self, t_meas, t_to):
        """The time [s] a prediction from ``t_meas`` to ``t_to`` really reaches (clamped to
        ``[t_meas, t_meas + max_horizon_s]``)."""
        return min(max(t_to, t_meas), t_meas + self.max_horizon_s)

    def predict(self, t_meas, position, velocity, t_to):
        """Position and velocity (new arrays) at ``horizon(t_meas, t_to)`` from those measured
        at ``t_meas``. Before the first recorded command the acceleration is taken as 0."""
        p = np.array(position, dtype=np.float64).reshape(3)
        v = np.array(velocity, dtype=np.float64).reshape(3)
        end = self.horizon(t_meas, t_to)
        if end <= t_meas:
            return p, v
        # acting at tau: the command issued last at or before tau - lag_s
        issue = self._t
        k = bisect.bisect_right(issue, t_meas - self.lag_s) - 1
        tau = t_meas
        while tau < end:
            nxt = issue[k + 1] + self.lag_s if k + 1 < len(issue) else math.inf
            seg_end = min(nxt, end)
            d = seg_end - tau
            if d > 0.0:
                a = self._a[k] if k >= 0 else _ZERO
                p += v * d + 0.5 * a * (d * d)
                v += a * d
            tau = seg_end
            k += 1
        return p, v
