"""The bridge's pieces that need no autopilot: flavours (modes, thrust semantics), the boot-time
clock, the tilt clip, the SET_ATTITUDE_TARGET it builds, its settings checks."""

import math
import types

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as dialect

from quad_fntsmc.core.mathutil import euler_to_quat, quat_to_euler
from quad_fntsmc.core.types import AttitudeSetpoint
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.mavlink import frames
from quad_fntsmc.mavlink.bridge import (TYPE_MASK_ATTITUDE, TYPE_MASK_RATES, BootClock, Bridge,
                                        BridgeConfig, _clip_tilt)
from quad_fntsmc.mavlink.flavours import ARDUPILOT, PX4, flavour_of

G = 9.80665


# ----- flavours ------------------------------------------------------------------------------
@pytest.mark.parametrize('flavour,name', [(ARDUPILOT, 'GUIDED'), (ARDUPILOT, 'BRAKE'),
                                          (ARDUPILOT, 'LAND'), (PX4, 'OFFBOARD'),
                                          (PX4, 'AUTO.LOITER'), (PX4, 'AUTO.LAND'),
                                          (PX4, 'POSCTL')])
def test_mode_numbers_round_trip(flavour, name):
    assert flavour.mode_name(flavour.custom_mode(name)) == name


def test_mode_encodings_are_the_autopilots():
    assert ARDUPILOT.custom_mode('GUIDED') == 4 and ARDUPILOT.custom_mode('BRAKE') == 17
    assert PX4.custom_mode('OFFBOARD') == 6 << 16                      # main 6, sub 0
    assert PX4.custom_mode('AUTO.LOITER') == (4 << 16) | (3 << 24)     # main 4, sub 3
    assert PX4.set_mode_params('AUTO.LAND')[:3] == (1, 4, 6)
    assert ARDUPILOT.mode_name(99) == 'MODE(99)'
    with pytest.raises(ConfigError, match="ArduCopter has no mode 'OFFBOARD'"):
        ARDUPILOT.set_mode_params('OFFBOARD')


def test_thrust_semantics():
    """Hover thrust at level -> the hover throttle; ArduPilot divides by cos(tilt) itself, so
    the bridge sends cos(tilt) of it; PX4 takes it as is; clamped to [0, 1]."""
    w = 1.5 * G
    assert PX4.normalised_thrust(w, w, 0.39, 0.0) == pytest.approx(0.39)
    assert ARDUPILOT.normalised_thrust(w, w, 0.39, 0.0) == pytest.approx(0.39)
    tilt = math.radians(30.0)
    assert ARDUPILOT.normalised_thrust(w, w, 0.39, tilt) == pytest.approx(0.39 * math.cos(tilt))
    assert PX4.normalised_thrust(w, w, 0.39, tilt) == pytest.approx(0.39)
    assert PX4.normalised_thrust(10 * w, w, 0.5, 0.0) == 1.0
    assert ARDUPILOT.normalised_thrust(-1.0, w, 0.5, 0.0) == 0.0


def test_flavour_from_the_heartbeat():
    assert flavour_of('ardupilot') is ARDUPILOT and flavour_of('px4', 'px4') is PX4
    with pytest.raises(ConfigError, match='expected px4, but the heartbeat says ardupilot'):
        flavour_of('ardupilot', 'px4')
    with pytest.raises(ConfigError, match='neither ArduPilot nor PX4'):
        flavour_of('other')
    with pytest.raises(ConfigError, match="autopilot: 'inav' is not one of"):
        flavour_of('px4', 'inav')


# ----- boot clock ------------------------------------------------------------------------------
def test_boot_clock_is_monotonic_and_finds_the_delay_floor():
    """Samples every 20 ms of boot time, received with 2-100 ms of random delay: the stamps
    keep the 20 ms spacing within 1 %, never go back, and approach receive - floor."""
    rng = np.random.default_rng(3)
    clock = BootClock()
    base = 1_800_000_000_000_000_000
    stamps, floor = [], 2_000_000
    for k in range(3000):
        boot_ms = 1000 + 20 * k
        delay = floor + int(rng.exponential(10e6)) if k % 50 else 100_000_000
        stamps.append(clock.stamp(boot_ms, base + boot_ms * 1_000_000 + delay))
    gaps = np.diff(stamps) * 1e-6
    assert gaps.min() >= 19.8 and gaps.max() <= 20.2
    # after convergence the map is within a few ms of send time + floor
    assert abs(stamps[-1] - (base + (1000 + 20 * 2999) * 1_000_000 + floor)) < 3_000_000


def test_boot_clock_restarts_on_a_reboot_or_a_jump():
    clock = BootClock()
    t = clock.stamp(5000, 10_000_000_000)
    assert clock.stamp(5020, 10_020_000_000) == t + 20_000_000
    assert clock.stamp(100, 10_040_000_000) == 10_040_000_000       # boot time went back
    assert clock.stamp(1120, 10_060_000_000) == 10_060_000_000      # 1 s early: jumped ahead


def test_boot_clock_ignores_a_late_burst_and_restarts_on_lost_time():
    """A receiver stalled for 0.6 s, then for 1.4 s (each backlog read in one burst, then the
    samples on time again): the stamps keep the 20 ms spacing and the map its offset. An
    autopilot that paused for 1.5 s (every sample late by 1.5 s from then on): after 1 s of
    late samples the map restarts at their floor."""
    clock = BootClock()
    base = 10_000_000_000
    delay = 5_000_000
    stamps = [clock.stamp(20 * k, base + 20 * k * 1_000_000 + delay) for k in range(100)]
    for k in range(100, 130):                         # all received at once, 0.6 s late
        stamps.append(clock.stamp(20 * k, base + 130 * 20_000_000 + delay))
    for k in range(130, 200):                         # a 1.4 s backlog, read within 0.1 s
        stamps.append(clock.stamp(20 * k, base + 200 * 20_000_000 + (k - 130) * 1_000_000))
    for k in range(200, 230):                         # the queue drained
        stamps.append(clock.stamp(20 * k, base + 20 * k * 1_000_000 + delay))
    gaps = np.diff(stamps)
    assert gaps.min() >= 19_800_000 and gaps.max() <= 20_200_000       # within 1 %, no jump
    assert abs(stamps[-1] - (base + 229 * 20_000_000 + delay)) < 100_000
    lost = 1_500_000_000
    late = [clock.stamp(20 * k, base + 20 * k * 1_000_000 + delay + lost + (k % 3) * 1_000_000)
            for k in range(230, 330)]
    restart = next(i for i, t in enumerate(late) if t > base + (230 + i) * 20_000_000 + lost / 2)
    assert 50 <= restart <= 51                        # 1 s of late samples at 20 ms
    assert abs(late[-1] - (base + 329 * 20_000_000 + delay + lost)) < 100_000   # their floor


# ----- tilt clip ---------------------------------------------------------------------------------
@pytest.mark.parametrize('roll,pitch,yaw', [(0.9, 0.0, 0.3), (0.5, -0.7, -2.0), (0.1, 0.1, 1.0)])
def test_tilt_clip_keeps_heading_and_limits_tilt(roll, pitch, yaw):
    q = np.zeros(4)
    euler_to_quat(roll, pitch, yaw, q)
    limit = math.radians(30.0)
    x, y, z, w, clipped = _clip_tilt(tuple(q), limit)
    tilt = frames.tilt_angle(*q)
    assert clipped == (tilt > limit)
    assert frames.tilt_angle(x, y, z, w) == pytest.approx(min(tilt, limit), abs=1e-12)
    # the body z axis turned in its vertical plane: the horizontal direction of the thrust stays
    def bz(q):
        x, y, z, w = q
        return np.array([2 * (x * z + w * y), 2 * (y * z - w * x)])
    a, b = bz(q), bz((x, y, z, w))
    assert a[0] * b[1] - a[1] * b[0] == pytest.approx(0.0, abs=1e-12)
    assert np.dot(a, b) > 0


# ----- SET_ATTITUDE_TARGET ----------------------------------------------------------------------
class _Sink:
    def odometry(self, x, stamp_ns):
        pass

    def status(self, values):
        pass

    def log(self, level, text):
        pass


def _bridge(flavour, level='attitude'):
    bridge = Bridge(BridgeConfig(level=level, mass_kg=1.5), _Sink())
    bridge.flavour, bridge.hover, bridge.tilt_max = flavour, 0.4, math.radians(45.0)
    bridge.link = types.SimpleNamespace(mav=dialect.MAVLink(None, srcSystem=255,
                                                            srcComponent=191), target=(1, 1))
    return bridge


def test_attitude_target_in_ned_frd_with_the_feed_forward():
    """Roll 10 deg right, nose 30 deg north of east (ENU yaw 30 deg = NED heading 60 deg),
    a roll rate of 0.5 rad/s and a yaw rate of 0.2 rad/s (FLU, counter-clockwise from above):
    on the wire roll 10 deg, heading 60 deg, rates (0.5, 0, -0.2) FRD, type_mask 0."""
    q = np.zeros(4)
    euler_to_quat(math.radians(10), 0.0, math.radians(30), q)
    thrust = 1.5 * G / math.cos(math.radians(10))
    msg = _bridge(PX4)._attitude_target(AttitudeSetpoint(thrust, q, (0.5, 0.0, 0.2)))
    assert msg.type_mask == TYPE_MASK_ATTITUDE
    e = np.zeros(3)
    w, x, y, z = msg.q
    quat_to_euler(np.array([x, y, z, w]), e)        # the same ZYX formulas in the NED frame
    assert np.degrees(e) == pytest.approx([10.0, 0.0, 60.0], abs=1e-5)
    assert (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate) == \
        pytest.approx((0.5, 0.0, -0.2), abs=1e-6)
    assert msg.thrust == pytest.approx(0.4 / math.cos(math.radians(10)), rel=1e-6)


def test_attitude_target_rates_level_and_refusals():
    bridge = _bridge(ARDUPILOT, level='rates')
    bridge.vehicle.attitude = (0, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    msg = bridge._attitude_target(AttitudeSetpoint(1.5 * G, (0, 0, 0, 1), (0.1, -0.2, 0.3)))
    assert msg.type_mask == TYPE_MASK_RATES
    assert (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate) == \
        pytest.approx((0.1, 0.2, -0.3), abs=1e-6)
    assert msg.thrust == pytest.approx(0.4)
    for bad in (AttitudeSetpoint(float('nan')), AttitudeSetpoint(-1.0),
                AttitudeSetpoint(10.0, body_rate=(math.inf, 0, 0))):
        assert bridge._attitude_target(bad) is None


@pytest.mark.parametrize('change,reason', [
    ({'hover_thrust': 1.2}, 'hover_thrust: 1.2 is outside (0, 1)'),
    ({'failsafe_action': 'loiter'}, "failsafe_action: 'loiter' is not one of"),
    ({'level': 'wrench'}, "the MAVLink bridge takes ['attitude', 'rates']"),
    ({'stream_timeout_s': 0.0}, 'stream_timeout_s: 0.0 must be a positive number'),
])
def test_settings_refused_with_the_reason(change, reason):
    with pytest.raises(ConfigError) as exc:
        BridgeConfig(**change).validate()
    assert reason in str(exc.value)


def test_setpoint_latency_is_reported_over_a_window():
    """Each setpoint's age against the odometry stamp it answers (the graph's latency): median
    and maximum over the last LATENCY_WINDOW setpoints in the status; unknown (NaN) without
    stamps."""
    from quad_fntsmc.mavlink.bridge import LATENCY_WINDOW
    bridge = _bridge(ARDUPILOT)
    bridge.link.counters = {}
    now = [10_000_000_000]
    bridge.now_ns = lambda: now[0]
    sp = AttitudeSetpoint(1.5 * G, np.array([0.0, 0.0, 0.0, 1.0]))
    bridge.setpoint(sp)
    assert math.isnan(bridge.status()['latency_p50_s'])
    for k, age_ms in enumerate([500] + [10, 20, 30] * LATENCY_WINDOW):
        now[0] += 20_000_000
        bridge.setpoint(sp, now[0] - age_ms * 1_000_000)
    status = bridge.status()
    assert status['latency_p50_s'] == pytest.approx(0.020)
    assert status['latency_max_s'] == pytest.approx(0.030)      # the 500 ms one has left
    assert bridge.counts['setpoints_in'] == 2 + 3 * LATENCY_WINDOW


def test_status_computes_outside_the_lock(monkeypatch):
    """The receive thread takes the bridge lock with every sample: the status takes copies
    under it and computes the latency figures after. A median that takes 0.3 s (numpy's first
    one imported numpy.ma, 0.5 s on a loaded machine, and stalled the odometry as tracking
    began) leaves the lock free."""
    import statistics
    import threading
    import time
    bridge = _bridge(ARDUPILOT)
    bridge.link.counters = {}
    bridge.latency_s.extend([0.01, 0.02, 0.03])
    slow = statistics.median

    def median(values):
        time.sleep(0.3)
        return slow(values)
    monkeypatch.setattr(statistics, 'median', median)
    out = {}
    worker = threading.Thread(target=lambda: out.update(bridge.status()))
    worker.start()
    time.sleep(0.1)                                   # inside the slow median by now
    free = bridge.lock.acquire(timeout=0.05)
    if free:
        bridge.lock.release()
    worker.join()
    assert free and out['latency_p50_s'] == pytest.approx(0.02)
