"""The scripted flight of ``quad-fntsmc launch --backend mavlink``, through the graph's services.

Phases, each with a timeout and the autopilot's reason when a step is refused: wait until the
autopilot is ready (estimator converged, pre-arm checks passed: the plant's ``~/status``),
take off with the autopilot's own controller (``plant/takeoff``, which arms first) and wait for
the height, start the trajectory where the vehicle hovers (``trajectory/start``), hand the
vehicle to the graph (``plant/track``), fly for the scenario's duration while watching that
tracking goes on, then land (``plant/land``) and wait for the disarm. A failure at any phase
(or a tracking that stops: a failsafe, a pilot's takeover) ends the flight with a landing
attempt and the reason.

It runs in a thread of its own beside the launcher's monitor, whose executor (spun by the
launcher's main loop) completes the service calls and delivers the status and odometry.
"""

import math
import threading
import time
from dataclasses import dataclass
from typing import Optional

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

SETTLE_S = 1.0
"""Hover this long at the take-off height before the trajectory starts."""


@dataclass(frozen=True)
class MissionConfig:
    """Timing of the scripted flight [s] and the take-off height [m]."""

    track_s: float
    takeoff_altitude_m: float = 5.0
    ready_timeout_s: float = 120.0
    takeoff_timeout_s: float = 40.0
    land_timeout_s: float = 90.0
    service_timeout_s: float = 15.0


class MissionFailed(Exception):
    """A phase of the flight could not be completed (the message says which and why)."""


class Mission(threading.Thread):
    """The flight (see the module docstring). ``phase`` says where it is, ``error`` why it
    stopped early (None: it flew), ``track_start_ns`` / ``track_end_ns`` bound the tracking in
    ROS time (the figures' window), ``done`` is set at the end."""

    def __init__(self, node, config, log):
        super().__init__(name='mission', daemon=True)
        self.node, self.config, self.log = node, config, log
        self.phase = 'starting'
        self.error: Optional[str] = None
        self.track_start_ns = self.track_end_ns = None
        self.done = threading.Event()
        self._status = {}
        self._height = None
        self._stop = threading.Event()
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(DiagnosticStatus, 'plant/status', self._on_status, latched)
        node.create_subscription(Odometry, 'odom', self._on_odom, QoSProfile(
            depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._clients = {name: node.create_client(Trigger, name)
                         for name in ('plant/takeoff', 'plant/track', 'plant/land',
                                      'trajectory/start')}

    def _on_status(self, msg):
        self._status = {kv.key: kv.value for kv in msg.values}

    def _on_odom(self, msg):
        self._height = msg.pose.pose.position.z

    def stop(self):
        """Ask the flight to end (it still lands)."""
        self._stop.set()

    # ----- the flight --------------------------------------------------------------------------
    def run(self):
        cfg = self.config
        try:
            self._enter('waiting for the autopilot')
            self._wait(lambda: self._status.get('ready') == 'true', cfg.ready_timeout_s,
                       lambda: f'the autopilot is not ready ({self._status_text()})')
            self._enter('taking off')
            self._call('plant/takeoff')
            z0 = self._height if self._height is not None else 0.0
            target = z0 + 0.95 * cfg.takeoff_altitude_m
            self._wait(lambda: self._height is not None and self._height >= target,
                       cfg.takeoff_timeout_s, lambda: f'height {self._height} m, not '
                                                      f'{target:.2f} m')
            time.sleep(SETTLE_S)
            self._enter('tracking')
            self._call('trajectory/start')
            self._call('plant/track')
            self.track_start_ns = self.node.get_clock().now().nanoseconds
            end = time.monotonic() + cfg.track_s
            while time.monotonic() < end and not self._stop.is_set():
                if self._status.get('tracking') == 'false':
                    why = self._status.get('reason', '')
                    msg = f'tracking stopped after {self._tracked_s():.1f} s: {why}'
                    raise MissionFailed(msg)
                time.sleep(0.05)
            self.track_end_ns = self.node.get_clock().now().nanoseconds
        except MissionFailed as exc:
            self.error = f'{self.phase}: {exc}'
            self.log(f'mission: {self.error}')
        finally:
            if self.track_start_ns is not None and self.track_end_ns is None:
                self.track_end_ns = self.node.get_clock().now().nanoseconds
            self._land()
            self.done.set()

    def _land(self):
        if self._status.get('armed') != 'true':
            return
        self._enter('landing')
        try:
            self._call('plant/land')
            self._wait(lambda: self._status.get('armed') == 'false', self.config.land_timeout_s,
                       lambda: f'still armed ({self._status_text()})')
            self._enter('landed')
        except MissionFailed as exc:
            self.error = self.error or f'landing: {exc}'
            self.log(f'mission: landing: {exc}')

    # ----- helpers -----------------------------------------------------------------------------
    def _enter(self, phase):
        self.phase = phase
        self.log(f'mission: {phase}')

    def _tracked_s(self):
        if self.track_start_ns is None:
            return 0.0
        return (self.node.get_clock().now().nanoseconds - self.track_start_ns) * 1e-9

    def _status_text(self):
        keys = ('state', 'mode', 'armed', 'prearm_ok', 'estimator_ok', 'position_valid',
                'reason')
        return ', '.join(f'{k} {self._status[k]}' for k in keys if k in self._status)

    def _wait(self, predicate, timeout_s, why):
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                raise MissionFailed(why())
            time.sleep(0.05)

    def _call(self, name):
        """Call a Trigger service; MissionFailed with its answer when it refuses."""
        client = self._clients[name]
        timeout = self.config.service_timeout_s
        self._wait(client.service_is_ready, timeout, lambda: f'no {name} service')
        future = client.call_async(Trigger.Request())
        self._wait(future.done, timeout, lambda: f'{name}: no answer in {timeout:g} s')
        result = future.result()
        if result is None or not result.success:
            reason = 'no response' if result is None else result.message
            msg = f'{name} refused: {reason}'
            raise MissionFailed(msg)
        self.log(f'mission: {name}: {result.message}')


def window_s(mission, metric_start_s):
    """(start, end) [s of ROS time] of the figures: from ``metric_start_s`` after the tracking
    started to its end; None before any tracking."""
    if mission.track_start_ns is None:
        return None
    start = mission.track_start_ns * 1e-9 + metric_start_s
    end = mission.track_end_ns * 1e-9 if mission.track_end_ns else math.inf
    return start, end
