"""Watchdogs and named failsafe states of the controller nodes (docs/interfaces.md, Failsafes).

Ages are measured in *node time* (sim time under ``use_sim_time``; in lockstep the input stamps,
:class:`StampClock`), so timeouts scale with the lockstep speed (PX4 #14283). A dead plant stops
sim time, so :class:`WatchdogClock` keeps counting on the wall clock once node time has not
advanced for ``stall_s`` of wall time.
"""

import enum
import math
import time

import numpy as np

from quad_fntsmc.core.types import AttitudeSetpoint
from quad_fntsmc.nodes.conversions import yaw_quaternion


class PositionMode(enum.Enum):
    """Failsafe state of the position loop."""

    NOMINAL = 'NOMINAL'
    HOLD = 'HOLD'                  # reference stale: closed-loop hold at the last reference position
    BLIND_HOLD = 'BLIND_HOLD'      # odometry stale/invalid: level, hover thrust
    BLIND_LAND = 'BLIND_LAND'      # BLIND_HOLD for hold_time_s: level, slow-descent thrust


class AttitudeMode(enum.Enum):
    """Failsafe state of the attitude loop."""

    NOMINAL = 'NOMINAL'
    LEVEL_DESCENT = 'LEVEL_DESCENT'    # setpoint stale: level attitude, slow-descent thrust
    BLIND_DESCENT = 'BLIND_DESCENT'    # odometry stale/invalid: zero torque, slow-descent thrust


class WatchdogClock:
    """Node time [s], continued on the wall clock while the node clock is stalled."""

    def __init__(self, node, stall_s):
        self._node = node
        self.stall_s = stall_s
        self._last_node = None
        self._last_wall = time.monotonic()

    def node_time(self):
        """The node clock [s] (sim time under ``use_sim_time``)."""
        return self._node.get_clock().now().nanoseconds * 1e-9

    def now(self):
        """Watchdog time [s]: node time, or (node time at stall) + wall time since then."""
        t = self.node_time()
        wall = time.monotonic()
        if self._last_node is None or t != self._last_node:
            self._last_node, self._last_wall = t, wall
            return t
        since = wall - self._last_wall
        return t + since if since > self.stall_s else t

    @property
    def stalled(self):
        """True when the node clock has not advanced for more than ``stall_s`` of wall time."""
        return time.monotonic() - self._last_wall > self.stall_s


class StampClock(WatchdogClock):
    """Lockstep watchdog time [s]: the newest input stamp seen, continued on the wall clock once
    no newer stamp has arrived for ``stall_s`` of wall time (a dead plant).

    In lockstep the controllers take time from their inputs' stamps, as PX4 takes it from the
    simulator's sensor messages: the failsafe decisions of a step then depend only on the
    messages, not on when ``/clock`` happened to arrive, so a run is reproducible.
    """

    def __init__(self, stall_s):
        super().__init__(None, stall_s)
        self._stamp_ns = None

    def observe(self, stamp_ns):
        """An input stamped ``stamp_ns`` [ns] arrived: the plant is alive, so the wall-clock
        continuation restarts here even if the stamp did not advance (a re-sent step; counting on
        from an earlier stall would make a fresh input look old and switch the step to HOLD)."""
        if self._stamp_ns is None or stamp_ns > self._stamp_ns:
            self._stamp_ns = stamp_ns
        self._last_node, self._last_wall = self.node_time(), time.monotonic()

    def node_time(self):
        return 0.0 if self._stamp_ns is None else self._stamp_ns * 1e-9


class Watchdog:
    """Time since the last good message of one input."""

    def __init__(self, timeout_s):
        self.timeout_s = timeout_s
        self.last = None

    def feed(self, t):
        """A good message arrived at watchdog time ``t`` [s]."""
        self.last = t

    def age(self, t):
        """Age [s] of the last good message (inf if none yet)."""
        return math.inf if self.last is None else max(t - self.last, 0.0)

    def fresh(self, t):
        """True when a good message arrived within ``timeout_s``."""
        return self.age(t) <= self.timeout_s

    def stale_reason(self, t, what):
        """Why the input ``what`` is stale at ``t``: 'no <what> yet' or '<what> age X s'."""
        return f'no {what} yet' if self.last is None else f'{what} age {self.age(t):.2f} s'


STARTUP_GRACE_S = 5.0
"""A failsafe entered because an input has not arrived yet is logged as information for this
long after the node started [s, wall time]; past it, as the warning it then is (a wrong topic)."""


class ModeLog:
    """Log mode changes once, and a reminder every 2 s while in a failsafe (throttled).

    ``waiting`` (an input never received yet) within ``STARTUP_GRACE_S`` of the start logs at
    info level: every start holds until the first odometry, and that is not a fault."""

    def __init__(self, node, initial):
        self._node = node
        self.mode = initial
        self.since = None
        self._started = time.monotonic()

    def set(self, mode, t, reason='', waiting=False):
        """Switch to ``mode`` at watchdog time ``t``; returns True on a change."""
        log = self._node.get_logger()
        quiet = waiting and time.monotonic() - self._started < STARTUP_GRACE_S
        if mode != self.mode:
            text = f'failsafe {self.mode.value} -> {mode.value}' + (f': {reason}' if reason else '')
            if mode.value == 'NOMINAL' or quiet:
                log.info(text)
            else:
                log.warning(text)
            self.mode, self.since = mode, t
            return True
        if mode.value != 'NOMINAL' and not quiet:
            log.warning(f'failsafe {mode.value} active' + (f': {reason}' if reason else ''),
                        throttle_duration_sec=2.0)
        return False

    def stale(self, mode, t, watchdog, what):
        """:meth:`set` ``mode`` because the input ``what`` of ``watchdog`` is stale at ``t``
        (waiting when it never arrived)."""
        return self.set(mode, t, watchdog.stale_reason(t, what), watchdog.last is None)

    def duration(self, t):
        """Time [s] spent in the current mode."""
        return 0.0 if self.since is None else t - self.since


def level_setpoint(yaw, thrust):
    """A level attitude setpoint at ``yaw`` [rad] with collective ``thrust`` [N]."""
    return AttitudeSetpoint(float(thrust), yaw_quaternion(yaw), np.zeros(3), np.zeros(3), True)


class RateMeter:
    """Achieved loop rate [Hz] in node time, over the interval between two reads."""

    def __init__(self):
        self._n = 0
        self._t0 = None
        self.total = 0

    def tick(self, t):
        """One loop iteration at node time ``t`` [s]."""
        if self._t0 is None:
            self._t0 = t
        self._n += 1
        self.total += 1

    def read(self, t):
        """Rate since the last read, then restart the window."""
        if self._t0 is None or t <= self._t0:
            rate = 0.0
        else:
            rate = self._n / (t - self._t0)
        self._n, self._t0 = 0, t
        return rate
