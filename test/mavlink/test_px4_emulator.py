"""The PX4 emulator alone, driven by the project's Link as a raw MAVLink client on loopback."""

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter

import pytest

from quad_fntsmc.errors import ConfigError
from quad_fntsmc.mavlink import frames
from quad_fntsmc.mavlink.flavours import PX4
from quad_fntsmc.mavlink.link import Link, LinkConfig, dialect as D
from quad_fntsmc.mavlink.px4_emulator import PARAMS, Px4Emulator

from mavtest import free_port, wait_until

LPN, ATT, ODOM, SYS, EXT, HOME, GPS = 32, 31, 331, 1, 245, 242, 24
LEVEL_Q = list(frames.quat_enu_flu_to_ned_frd(0.0, 0.0, 0.0, 1.0))   # level, nose east (boot)


class Client:
    """A Link to the emulator that records every message with its arrival time."""

    def __init__(self, port):
        self.link = Link(LinkConfig(url=f'udpin:127.0.0.1:{port}', target_system=1,
                                    target_component=1), log=lambda text: None)
        self.link.open()
        self.messages = []
        self.lock = threading.Lock()

    def start(self, timeout_s=5.0):
        self.link.wait_heartbeat(timeout_s=timeout_s)
        self.link.start(self._on_message)
        return self

    def _on_message(self, msg):
        with self.lock:
            self.messages.append((time.monotonic(), msg))

    def of_type(self, kind, since=-math.inf, until=math.inf):
        with self.lock:
            return [m for t, m in self.messages if m.get_type() == kind and since <= t < until]

    def kinds(self, since=-math.inf):
        with self.lock:
            return Counter(m.get_type() for t, m in self.messages if t >= since)

    def command(self, command, *params, **kwargs):
        return self.link.command_long(command, params, **kwargs)

    def set_mode(self, name):
        return self.command(D.MAV_CMD_DO_SET_MODE, *PX4.set_mode_params(name))

    def attitude_target(self, thrust, q=None, rates=(0.0, 0.0, 0.0), type_mask=0):
        mav = self.link.mav
        self.link.send(mav.set_attitude_target_encode(0, 1, 1, type_mask, q or LEVEL_Q, *rates,
                                                      thrust))


class Streamer:
    """Sends SET_ATTITUDE_TARGET at ``rate_hz`` from a thread (settable thrust and mask)."""

    def __init__(self, client, rate_hz=50.0, thrust=0.0, type_mask=0):
        self.client, self.period = client, 1.0 / rate_hz
        self.thrust, self.type_mask = thrust, type_mask
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop_event.wait(self.period):
            self.client.attitude_target(self.thrust, type_mask=self.type_mask)

    def stop(self):
        self.stop_event.set()
        self.thread.join(1.0)


@pytest.fixture
def make():
    """make(**emulator settings) -> (emulator, client), both started; closed afterwards."""
    made = []

    def factory(**settings):
        port = free_port()
        client = Client(port)
        emulator = Px4Emulator(client_port=port, **settings)
        made.append((emulator, client))
        emulator.start()
        return emulator, client.start()
    yield factory
    for emulator, client in made:
        emulator.stop()
        client.link.close()


def armed_in_air(make, altitude_m=1.5, **settings):
    """An emulator hovering in AUTO.LOITER at ``altitude_m`` after NAV_TAKEOFF (NaN altitude:
    MIS_TAKEOFF_ALT)."""
    params = {'MIS_TAKEOFF_ALT': altitude_m, **settings.pop('params', {})}
    emulator, client = make(ready_after_s=0.0, params=params, **settings)
    assert client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).accepted
    assert client.command(D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan,
                          math.nan).accepted
    assert wait_until(lambda: emulator.mode == 'AUTO.LOITER', 8.0)
    assert wait_until(lambda: max(abs(v) for v in emulator.velocity_enu) < 0.02, 3.0)
    return emulator, client


# ---------------------------------------------------------------------------------------------
def test_the_constructor_checks_and_opens_nothing():
    port = free_port()
    emulator = Px4Emulator(client_port=port)
    assert emulator.port is None and not emulator.running
    emulator.stop()                      # stop before start: a no-op, and idempotent
    emulator.stop()
    for bad in ({'client_port': 0}, {'client_port': port, 'hover_thrust': 1.0},
                {'client_port': port, 'rate_hz': 1050.0},
                {'client_port': port, 'params': {'NO_SUCH_PARAM': 1}},
                {'client_port': port, 'params': {'COM_OBL_RC_ACT': 4.5}}):
        with pytest.raises(ConfigError):
            Px4Emulator(**bad)
    with pytest.raises(ConfigError, match='probability'):
        emulator.faults.drop_out = 1.5


def test_start_runs_and_stop_is_quick_and_idempotent():
    with Px4Emulator(client_port=free_port(), log=lambda text: None) as emulator:
        assert emulator.running and emulator.port is not None
        assert wait_until(lambda: emulator.time_s > 0.1, 1.0)
        with pytest.raises(Exception, match='twice'):
            emulator.start()
        began = time.monotonic()
        emulator.stop()
        assert time.monotonic() - began < 1.0
        assert not emulator.running
        emulator.stop()


def test_heartbeat_says_px4_loiter_and_nothing_else_is_sent_unasked(make):
    emulator, client = make()
    t0 = time.monotonic()
    time.sleep(1.1)
    heartbeats = client.of_type('HEARTBEAT', since=t0)
    assert set(client.kinds(since=t0)) == {'HEARTBEAT'}        # a quiet link until asked
    assert 1 <= len(heartbeats) <= 2
    hb = heartbeats[-1]
    assert (hb.type, hb.autopilot) == (D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_PX4)
    assert hb.base_mode == D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == 4 << 16 | 3 << 24 == PX4.custom_mode('AUTO.LOITER')
    assert hb.system_status == D.MAV_STATE_STANDBY
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    emulator.takeover('POSCTL')                                 # an RC pilot: at once
    assert emulator.mode == 'POSCTL'
    assert wait_until(lambda: client.of_type('HEARTBEAT')[-1].custom_mode == 3 << 16, 1.5)
    with pytest.raises(ConfigError, match='cannot fly'):
        emulator.takeover('ACRO')


def test_streams_start_on_request_at_the_requested_rate_and_stop(make):
    emulator, client = make()
    assert client.link.set_message_interval(LPN, 50.0).accepted
    assert client.link.set_message_interval(ATT, 20.0).accepted
    assert client.link.set_message_interval(ODOM, 10.0).accepted
    assert client.link.set_message_interval(30, 10.0).result == D.MAV_RESULT_UNSUPPORTED
    time.sleep(0.2)
    t0 = time.monotonic()
    time.sleep(1.0)
    counts = client.kinds(since=t0)
    for kind, hz in (('LOCAL_POSITION_NED', 50), ('ATTITUDE_QUATERNION', 20), ('ODOMETRY', 10)):
        rate = counts[kind] / 1.0
        assert abs(rate - hz) <= 0.2 * hz, (kind, rate)
    assert 'ATTITUDE' not in counts
    odom = client.of_type('ODOMETRY')[-1]
    assert (odom.frame_id, odom.child_frame_id) == (D.MAV_FRAME_LOCAL_NED, D.MAV_FRAME_BODY_FRD)
    assert odom.q == pytest.approx(LEVEL_Q, abs=1e-6)          # boots level, nose east
    att = client.of_type('ATTITUDE_QUATERNION')[-1]
    assert [att.q1, att.q2, att.q3, att.q4] == pytest.approx(LEVEL_Q, abs=1e-6)
    lpn = client.of_type('LOCAL_POSITION_NED')[-1]
    assert (lpn.x, lpn.y, lpn.z) == (0.0, 0.0, 0.0)
    assert abs(lpn.time_boot_ms * 1e-3 - emulator.time_s) < 0.1
    assert client.link.set_message_interval(LPN, 0.0).accepted      # 0 stops it (the link: -1)
    time.sleep(0.1)
    t1 = time.monotonic()
    time.sleep(0.4)
    assert client.kinds(since=t1)['LOCAL_POSITION_NED'] == 0
    assert client.kinds(since=t1)['ATTITUDE_QUATERNION'] > 0


def test_unknown_commands_are_unsupported_and_home_can_be_requested(make):
    emulator, client = make(home_amsl_m=500.25)
    result = client.command(D.MAV_CMD_DO_SET_SERVO, 1, 1500)
    assert result.result == D.MAV_RESULT_UNSUPPORTED
    assert client.command(D.MAV_CMD_REQUEST_MESSAGE, HOME).accepted
    assert wait_until(lambda: client.of_type('HOME_POSITION'), 1.0)
    assert client.of_type('HOME_POSITION')[-1].altitude == 500250      # mm AMSL
    assert client.command(D.MAV_CMD_REQUEST_MESSAGE, 30).result == D.MAV_RESULT_UNSUPPORTED
    assert client.set_mode('ACRO').result == D.MAV_RESULT_TEMPORARILY_REJECTED
    assert [c.command for c in emulator.commands] == [D.MAV_CMD_DO_SET_SERVO,
                                                     D.MAV_CMD_REQUEST_MESSAGE,
                                                     D.MAV_CMD_REQUEST_MESSAGE,
                                                     D.MAV_CMD_DO_SET_MODE]
    assert emulator.commands[0].params == (1.0, 1500.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_arming_is_refused_with_a_reason_until_ready(make):
    emulator, client = make(ready_after_s=1.0)
    for msg_id in (SYS, GPS):
        assert client.link.set_message_interval(msg_id, 10.0).accepted
    refused = client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert refused.result == D.MAV_RESULT_TEMPORARILY_REJECTED
    assert refused.text.startswith('Arming denied: ')
    assert not emulator.armed
    assert not client.of_type('SYS_STATUS')[-1].onboard_control_sensors_health & \
        D.MAV_SYS_STATUS_PREARM_CHECK
    assert wait_until(lambda: emulator.time_s > 1.15, 2.0)
    # the next SYS_STATUS (10 Hz) says so: on a loaded machine the last one received may still
    # be one sent before the second
    assert wait_until(lambda: client.of_type('SYS_STATUS')[-1].onboard_control_sensors_health &
                      D.MAV_SYS_STATUS_PREARM_CHECK, 1.0)
    assert client.of_type('GPS_RAW_INT')[-1].fix_type == 3
    assert client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).accepted
    assert wait_until(lambda: client.link.last_heartbeat[1].armed, 1.5)
    hb = client.link.last_heartbeat[1]
    assert hb.base_mode == D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | D.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == D.MAV_STATE_ACTIVE
    assert client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 0).accepted     # on the ground
    assert not emulator.armed


def test_offboard_needs_a_setpoint_stream_and_its_loss_holds(make):
    emulator, client = make(ready_after_s=0.0)
    assert client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).accepted
    refused = client.set_mode('OFFBOARD')
    assert refused.result == D.MAV_RESULT_TEMPORARILY_REJECTED
    assert 'no offboard signal' in refused.text
    client.attitude_target(0.0)                       # one setpoint is no stream (>= 2 Hz)
    assert not client.set_mode('OFFBOARD').accepted
    stream = Streamer(client, rate_hz=20.0)           # zero thrust: it stays on the ground
    assert wait_until(lambda: emulator.setpoint_count >= 5, 2.0)
    assert client.set_mode('OFFBOARD').accepted
    assert emulator.mode == 'OFFBOARD'
    stream.stop()
    stopped = time.monotonic()
    loss_s = emulator.param('COM_OF_LOSS_T')
    assert wait_until(lambda: emulator.mode != 'OFFBOARD', loss_s + 0.3)
    elapsed = time.monotonic() - stopped
    assert emulator.mode == 'AUTO.LOITER'                  # COM_OBL_RC_ACT 0 -> Hold here
    assert loss_s - 0.1 < elapsed < loss_s + 0.3
    assert any(s.text.startswith('Failsafe activated: no offboard')
               for s in emulator.statustexts)


def test_offboard_loss_lands_with_com_obl_rc_act_4_and_params_are_px4_encoded(make):
    emulator, client = make(ready_after_s=0.0)
    link = client.link
    assert link.param_read('COM_OBL_RC_ACT') == 0.0                   # INT32, bytewise
    assert link.param_read('MPC_TILTMAX_AIR') == pytest.approx(45.0)
    assert link.param_set('COM_OBL_RC_ACT', 4, param_type=D.MAV_PARAM_TYPE_INT32) == 4.0
    assert emulator.param('COM_OBL_RC_ACT') == 4
    # as PX4: the wrong type or an unknown name sets nothing and gets no PARAM_VALUE
    assert link.param_set('COM_OBL_RC_ACT', 5, timeout_s=0.2, retries=0) is None
    assert link.param_set('NO_SUCH_PARAM', 1.0, timeout_s=0.2, retries=0) is None
    assert emulator.param('COM_OBL_RC_ACT') == 4
    texts = [s.text for s in emulator.statustexts]
    assert '[pm] param types mismatch param: COM_OBL_RC_ACT' in texts
    assert '[pm] unknown param: NO_SUCH_PARAM' in texts
    assert link.param_set('COM_OF_LOSS_T', 0.5) == pytest.approx(0.5)
    assert client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).accepted
    stream = Streamer(client, rate_hz=20.0)
    assert wait_until(lambda: emulator.setpoint_count >= 3, 2.0)
    assert client.set_mode('OFFBOARD').accepted
    stream.stop()
    assert wait_until(lambda: emulator.mode == 'AUTO.LAND', 0.5 + 0.3)


def test_takeoff_climbs_at_the_takeoff_speed_then_land_disarms(make):
    emulator, client = make(ready_after_s=0.0, home_amsl_m=400.0)
    assert client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1).accepted
    assert client.command(D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan,
                          401.2).accepted                            # param7: AMSL
    track = []
    assert wait_until(lambda: track.append((time.monotonic(), emulator.position_enu[2]))
                      or emulator.mode == 'AUTO.LOITER', 6.0)
    climb = [(t, z) for t, z in track if 0.3 <= z <= 0.9]
    speed = (climb[-1][1] - climb[0][1]) / (climb[-1][0] - climb[0][0])
    assert speed == pytest.approx(emulator.param('MPC_TKO_SPEED'), rel=0.2)
    time.sleep(0.5)
    assert abs(emulator.position_enu[2] - 1.2) < 0.2
    assert max(z for _, z in track) < 1.4
    refused = client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 0)       # in the air: no
    assert refused.result == D.MAV_RESULT_TEMPORARILY_REJECTED
    assert 'not landed' in refused.text
    assert client.command(D.MAV_CMD_NAV_LAND).accepted
    track = []
    assert wait_until(lambda: track.append((time.monotonic(), emulator.position_enu[2]))
                      or emulator.landed, 6.0)
    touchdown = next(t for t, z in track if z <= 1e-3)
    descent = [(t, z) for t, z in track if 0.3 <= z <= 0.9]
    speed = (descent[0][1] - descent[-1][1]) / (descent[-1][0] - descent[0][0])
    assert speed == pytest.approx(emulator.param('MPC_LAND_SPEED'), rel=0.2)
    assert wait_until(lambda: not emulator.armed, 4.0)
    after = time.monotonic() - touchdown      # land detector (1 s) + COM_DISARM_LAND (2 s)
    assert 2.8 < after < 3.6
    texts = [s.text for s in emulator.statustexts]
    assert texts.index('Takeoff detected') < texts.index('Landing detected') < \
        texts.index('Disarmed by landing')


def test_hover_throttle_holds_altitude_in_offboard(make):
    emulator, client = armed_in_air(make, altitude_m=1.0, hover_thrust=0.4)
    hover = client.link.param_read('MPC_THR_HOVER')
    assert hover == pytest.approx(0.4)
    stream = Streamer(client, rate_hz=50.0, thrust=hover)           # level attitude, hover
    try:
        assert wait_until(lambda: emulator.setpoint_count >= 5, 1.0)
        assert client.set_mode('OFFBOARD').accepted
        z0 = emulator.position_enu[2]
        heights = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            heights.append(emulator.position_enu[2])
            time.sleep(0.02)
        assert max(abs(z - z0) for z in heights) < 0.05
        stream.type_mask = 128                   # ATTITUDE_IGNORE: body rates 0 + thrust
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            heights.append(emulator.position_enu[2])
            time.sleep(0.02)
        assert max(abs(z - z0) for z in heights) < 0.05
        assert emulator.mode == 'OFFBOARD'
    finally:
        stream.stop()


def test_faults_mute_drop_duplicate_delay(make):
    emulator, client = make(ready_after_s=0.0, seed=7)
    assert client.link.set_message_interval(LPN, 100.0).accepted
    emulator.faults.mute = True                          # a cut cable: nothing at all
    time.sleep(0.1)
    t0 = time.monotonic()
    time.sleep(0.6)
    assert sum(client.kinds(since=t0).values()) == 0
    emulator.faults.mute = False
    emulator.faults.heartbeat = False                    # only the heartbeat stops
    t0 = time.monotonic()
    time.sleep(1.1)
    counts = client.kinds(since=t0)
    assert counts['HEARTBEAT'] == 0 and counts['LOCAL_POSITION_NED'] > 80
    emulator.faults.heartbeat = True
    emulator.faults.drop_out = 0.5
    t0 = time.monotonic()
    time.sleep(1.5)
    rate = client.kinds(since=t0)['LOCAL_POSITION_NED'] / 1.5
    assert 50.0 * 0.7 < rate < 50.0 * 1.3                # half of 100 Hz
    emulator.faults.drop_out = 0.0
    emulator.faults.duplicate = 0.3
    t0 = time.monotonic()
    time.sleep(0.5)
    stamps = Counter(m.time_boot_ms for m in client.of_type('LOCAL_POSITION_NED', since=t0))
    twice = sum(1 for n in stamps.values() if n == 2)
    assert 5 <= twice <= 0.6 * len(stamps) and max(stamps.values()) == 2
    emulator.faults.duplicate = 0.0
    emulator.faults.delay_s = 0.2
    sent = time.monotonic()
    assert client.link.set_message_interval(LPN, 50.0, timeout_s=1.0).accepted
    assert time.monotonic() - sent >= 0.2
    emulator.faults.delay_s = 0.0
    emulator.faults.drop_in = 1.0
    result = client.command(D.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.2, retries=0)
    assert result.result is None and not emulator.armed
    assert emulator.counters['dropped_in'] >= 1 and emulator.counters['muted'] > 0


def test_the_command_line_runs_until_ctrl_c():
    port = free_port()
    client = Client(port)
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    process = subprocess.Popen([sys.executable, '-m', 'quad_fntsmc.mavlink.px4_emulator',
                                '--port', str(port), '--param', 'COM_OBL_RC_ACT=4'],
                               stderr=subprocess.PIPE, env=env, text=True)
    try:
        client.start(timeout_s=30.0)         # a new interpreter loads numba's kernels first
        assert client.link.last_heartbeat[1].autopilot == 'px4'
        assert client.link.param_read('COM_OBL_RC_ACT') == 4.0
        process.send_signal(signal.SIGINT)
        assert process.wait(15.0) == 0           # 0.7 s here when the machine is idle
        assert 'Ctrl-C stops' in process.stderr.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        client.link.close()


def test_the_parameter_table_has_px4_defaults():
    defaults = {name: entry[0] for name, entry in PARAMS.items()}
    assert defaults['COM_OF_LOSS_T'] == 1.0 and defaults['COM_OBL_RC_ACT'] == 0
    assert defaults['COM_DISARM_LAND'] == 2.0 and defaults['COM_DISARM_PRFLT'] == 10.0
    assert defaults['MIS_TAKEOFF_ALT'] == 2.5 and defaults['MPC_TILTMAX_AIR'] == 45.0
    assert defaults['MPC_LAND_SPEED'] == 0.7 and defaults['MPC_TKO_SPEED'] == 1.5
