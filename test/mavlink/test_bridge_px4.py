"""The MAVLink bridge against the PX4 emulator, with the core FNTSMC + RBFNN position loop in the
sink's odometry callback (as the ROS graph runs it). The emulator's physics is the project's own
simulator, so the tracking bounds are sanity bounds, not a claim about real PX4.

The bridge's watchdog timeouts get some margin here (``TIMEOUTS``): on a loaded 2-CPU machine the
whole odometry -> controller -> setpoint chain (emulator, link, controller: one Python process)
was seen to stall for more than the default 0.3 s setpoint timeout. Every timing check is relative
to the configured value."""

import math
import threading
import time

import numpy as np
import pytest

from quad_fntsmc.core.controllers import make_position_controller
from quad_fntsmc.core.trajectory import Circle, Hover
from quad_fntsmc.core.types import Reference, State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.mavlink.bridge import Bridge, BridgeConfig
from quad_fntsmc.mavlink.link import LinkConfig, dialect as D
from quad_fntsmc.mavlink.px4_emulator import Px4Emulator

from mavtest import free_port, wait_until

TIMEOUTS = {'setpoint_timeout_s': 0.6, 'stream_timeout_s': 0.8, 'heartbeat_timeout_s': 2.0}
"""Bridge watchdog settings of these tests [s] (defaults 0.3, 0.5, 3.5)."""
SET_MODE = D.MAV_CMD_DO_SET_MODE
OFFBOARD_MAIN = 6


def yaw_of(q):
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Sink:
    """A BridgeSink running the position controller on each odometry sample while ``plan`` is
    set and ``feeding`` is True; records the tracking error and everything the bridge says."""

    def __init__(self):
        self.bridge = None
        self.plan = None                 # (controller, trajectory): replaced as a whole
        self.feeding = True
        self.count = 0
        self.last = None
        self.arrivals = []               # time.monotonic() of each odometry sample
        self.errors = []                 # (stamp [s], |p - p_ref| [m])
        self.logs, self.statuses = [], []
        self.lock = threading.Lock()

    def fly(self, trajectory, controller=None):
        """Follow ``trajectory`` (a new FNTSMC + RBFNN position loop unless ``controller``)."""
        ctrl = controller or make_position_controller('fntsmc_rbfnn', VehicleParams(),
                                                      rate_hz=50.0)
        self.plan = (ctrl, trajectory)
        return ctrl

    def odometry(self, x, stamp_ns):
        with self.lock:
            self.count += 1
            self.last = np.array(x)
            self.arrivals.append(time.monotonic())
        plan = self.plan
        if plan is None or not self.feeding:
            return
        ctrl, trajectory = plan
        t = stamp_ns * 1e-9
        reference = Reference.from_array(trajectory.sample(t))
        sp, _ = ctrl.update(t, State(x[0:3], x[3:6], x[6:10], x[10:13]), reference)
        with self.lock:
            self.errors.append((t, float(np.linalg.norm(x[0:3] - reference.position))))
        self.bridge.setpoint(sp)

    def status(self, values):
        self.statuses.append(dict(values))

    def log(self, level, text):
        self.logs.append((level, text))

    def worst_gap(self):
        """The longest time between two odometry samples so far [s] (for failure messages)."""
        with self.lock:
            return float(np.diff(self.arrivals).max()) if len(self.arrivals) > 1 else math.inf

    def rmse(self, since):
        with self.lock:
            errors = [e for t, e in self.errors if t >= since]
        assert len(errors) > 20, f'only {len(errors)} samples'
        return math.sqrt(sum(e * e for e in errors) / len(errors))


@pytest.fixture
def rig():
    """rig(emulator settings, bridge settings) -> (emulator, bridge, sink); all closed after."""
    made = []

    def factory(emulator_settings=None, **bridge_settings):
        port = free_port()
        emulator = Px4Emulator(client_port=port, **(emulator_settings or {}))
        sink = Sink()
        config = BridgeConfig(link=LinkConfig(url=f'udpin:127.0.0.1:{port}'), autopilot='px4',
                              **{**TIMEOUTS, **bridge_settings})
        bridge = Bridge(config, sink)
        sink.bridge = bridge
        made.append((emulator, bridge))
        emulator.start()
        bridge.connect()
        return emulator, bridge, sink
    yield factory
    for emulator, bridge in made:
        bridge.close()
        emulator.stop()


def take_off(bridge, sink, height_m):
    """Take off with PX4's own AUTO.TAKEOFF and wait until it holds (AUTO.LOITER, at rest)."""
    outcome = bridge.takeoff(height_m)
    assert outcome.ok, outcome.message
    assert bridge.wait_altitude(height_m, 8.0).ok
    assert wait_until(lambda: bridge.status()['mode'] == 'AUTO.LOITER' and
                      np.abs(sink.last[3:6]).max() < 0.05, 5.0)
    return sink.last[0:3].copy(), yaw_of(sink.last[6:10])


def hover_here(sink):
    """Follow a hover reference anchored at the vehicle's position and heading now."""
    x = sink.last
    return sink.fly(Hover(position=x[0:3], yaw=yaw_of(x[6:10])))


def mode_commands(emulator, since=0):
    """The DO_SET_MODE records of the emulator from index ``since``."""
    return [c for c in emulator.commands[since:] if c.command == SET_MODE]


def test_mission_hover_circle_offboard_loss_and_land(rig):
    # short landing timers (the emulator's own test checks PX4's defaults)
    emulator, bridge, sink = rig({'ready_after_s': 1.5, 'hover_thrust': 0.45,
                                  'params': {'MPC_TILTMAX_AIR': 40.0, 'LNDMC_TRIG_TIME': 0.5,
                                             'COM_DISARM_LAND': 0.5}})
    assert bridge.flavour.name == 'px4'
    assert bridge.hover == pytest.approx(0.45)                      # MPC_THR_HOVER
    assert bridge.tilt_max == pytest.approx(math.radians(40.0))     # MPC_TILTMAX_AIR
    assert emulator.time_s < 1.5
    refused = bridge.arm()
    assert not refused.ok and 'Arming denied: ' in refused.message   # the emulator's reason
    assert bridge.wait_ready(5.0).ok
    p0, yaw0 = take_off(bridge, sink, 1.0)
    assert p0[2] == pytest.approx(1.0, abs=0.2)

    # track: the stream runs before the switch to OFFBOARD (PX4's proof of life)
    sink.fly(Hover(position=p0, yaw=yaw0))
    assert emulator.setpoint_count == 0                  # nothing is sent until track()
    outcome = bridge.track()
    assert outcome.ok, f'{outcome.message} (worst odometry gap {sink.worst_gap():.3f} s)'
    assert emulator.mode == 'OFFBOARD'
    (offboard,) = [c for c in mode_commands(emulator) if c.params[1] == OFFBOARD_MAIN]
    assert offboard.result == D.MAV_RESULT_ACCEPTED and offboard.setpoints >= 10

    time.sleep(0.3)
    since = time.time()
    time.sleep(1.5)
    assert sink.rmse(since) < 0.05                       # hover
    x = sink.last
    start = time.time() + 0.1
    sink.fly(Circle(center=x[0:3] - (1.0, 0.0, 0.0), radius=1.0, omega=1.0, ramp=2.0,
                    yaw=yaw_of(x[6:10]), t0=start), controller=sink.plan[0])
    time.sleep(4.5)                                     # the ramp, then 2.5 s at speed
    assert sink.rmse(start) < 0.10                       # circle R 1 m at 1 m/s, with its ramp
    assert bridge.status()['tracking'] and bridge.counts['tilt_clipped'] == 0

    # offboard loss seen from both sides: our setpoints stop -> the bridge commands hold
    sink.feeding = False
    stopped = time.monotonic()
    limit = bridge.config.setpoint_timeout_s + 0.2
    assert wait_until(lambda: bridge.state == 'FAILSAFE', limit)
    assert wait_until(lambda: emulator.mode == 'AUTO.LOITER', limit - (time.monotonic() - stopped)
                      + 0.1)
    assert not bridge.tracking
    count = emulator.setpoint_count
    time.sleep(0.3)
    assert emulator.setpoint_count == count              # the stream stopped
    assert mode_commands(emulator)[-1].params[1:3] == (4.0, 3.0)     # AUTO.LOITER
    assert not any('no offboard' in s.text for s in emulator.statustexts)  # we were first

    assert bridge.land().ok
    outcome = bridge.wait_disarmed(10.0)
    assert outcome.ok, outcome.message
    assert emulator.landed and emulator.position_enu[2] == 0.0


def test_takeover_is_respected_and_link_losses_latch(rig):
    emulator, bridge, sink = rig({'ready_after_s': 0.3})
    assert bridge.wait_ready(3.0).ok
    take_off(bridge, sink, 1.0)
    hover_here(sink)
    outcome = bridge.track()
    assert outcome.ok, f'{outcome.message} (worst odometry gap {sink.worst_gap():.3f} s)'

    # an RC pilot takes over at once, right after the bridge's own switch to OFFBOARD: still
    # someone else's mode change (any mode but OFFBOARD while tracking is)
    seen = len(emulator.commands)
    emulator.takeover('POSCTL')
    assert wait_until(lambda: bridge.state == 'TAKEN_OVER', 1.5)
    assert not bridge.tracking
    count = emulator.setpoint_count
    time.sleep(0.6)
    assert emulator.setpoint_count == count              # streaming stopped
    assert mode_commands(emulator, since=seen) == []     # and the change is not fought
    assert emulator.mode == 'POSCTL'

    # tracking again, then the cable is cut: LINK_LOST within stream_timeout_s
    hover_here(sink)
    outcome = bridge.track()
    assert outcome.ok, f'{outcome.message} (worst odometry gap {sink.worst_gap():.3f} s)'
    assert emulator.mode == 'OFFBOARD'
    logged = len(sink.logs)
    emulator.faults.mute = True
    muted = time.monotonic()
    assert wait_until(lambda: bridge.state == 'LINK_LOST',
                      bridge.config.stream_timeout_s + 0.2)
    assert time.monotonic() - muted > bridge.config.stream_timeout_s - 0.1
    assert not bridge.tracking and not bridge.status()['link_ok']
    # the emulator sees the stream stop and fails safe on its own (COM_OF_LOSS_T)
    assert wait_until(lambda: emulator.mode == 'AUTO.LOITER',
                      emulator.param('COM_OF_LOSS_T') + 0.5)
    emulator.faults.mute = False
    count = sink.count
    assert wait_until(lambda: sink.count > count + 10 and bridge.status()['link_ok'], 1.5)
    time.sleep(0.3)
    assert not bridge.tracking and bridge.status()['state'] == 'LINK_LOST'   # nothing resumed
    sent = emulator.setpoint_count
    time.sleep(0.3)
    assert emulator.setpoint_count == sent
    # the graph's setpoints follow the odometry, so they stopped with the cut too: that is the
    # link's failsafe, not the setpoint one (no hold command sent into a dead link)
    assert not any('autopilot -> AUTO.LOITER' in text for _, text in sink.logs[logged:])


def test_heartbeat_loss_alone_is_a_link_loss(rig):
    # a long stream timeout, so that only the heartbeat can be what is missing
    emulator, bridge, sink = rig({'ready_after_s': 0.0}, stream_timeout_s=5.0)
    assert wait_until(lambda: sink.count > 10, 2.0)
    emulator.faults.heartbeat = False
    stopped = time.monotonic()
    limit = bridge.config.heartbeat_timeout_s
    assert wait_until(lambda: not bridge.status()['link_ok'], limit + 0.3)
    assert time.monotonic() - stopped > limit - 1.1      # the last heartbeat came <= 1 s before
    assert bridge.state == 'LINK_LOST' and 'heartbeat' in bridge.reason
    count = sink.count
    time.sleep(0.2)
    assert sink.count == count                           # no odometry while the link is lost
    emulator.faults.heartbeat = True
    assert wait_until(lambda: bridge.status()['link_ok'], 1.5)
    assert wait_until(lambda: sink.count > count, 0.5)
