"""The MAVLink link on real loopback sockets, against small pymavlink peers (and ArduPilot SITL).

Every peer is a pymavlink connection with its own thread playing a tiny autopilot: it sends
heartbeats and answers COMMAND_LONG, PARAM_REQUEST_READ and PARAM_SET as told.
"""

import os
import random
import signal
import socket
import subprocess
import threading
import time

import pytest

from quad_fntsmc.errors import ConfigError, LinkError
from quad_fntsmc.mavlink import frames
from quad_fntsmc.mavlink import link as L
from quad_fntsmc.mavlink.link import Link, LinkConfig

from pymavlink import mavutil  # noqa: I001  (after link: it sets MAVLINK20 first)

from mavtest import free_port, wait_until

D = L.dialect
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))


def ack(result, before=(), after=(), delay_s=0.0):
    """One COMMAND_ACK a Peer sends after delay_s, with (severity, text) STATUSTEXTs around it."""
    return {'result': result, 'before': before, 'after': after, 'delay_s': delay_s}


CRIT, INFO = D.MAV_SEVERITY_CRITICAL, D.MAV_SEVERITY_INFO


class Peer:
    """A pymavlink stand-in for an autopilot (or any other MAVLink node).

    acks: {command: [ack(...), ...]} - the answers to one COMMAND_LONG, sent in order;
    params: {name: (value, MAV_PARAM_TYPE)}; echo_type: the type PARAM_SET echoes (None = as set).
    """

    def __init__(self, url, system=1, component=1, autopilot=3, mav_type=2, key=None,
                 heartbeat_s=0.05, base_mode=0, custom_mode=0, echo_type=None):
        self.conn = mavutil.mavlink_connection(url, source_system=system,
                                               source_component=component)
        self.conn.mav = D.MAVLink(self.conn, srcSystem=system, srcComponent=component)
        self.conn.mav.robust_parsing, self.conn.first_byte = True, False
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.heartbeat = (mav_type, autopilot, base_mode, custom_mode, D.MAV_STATE_STANDBY)
        self.heartbeat_s = heartbeat_s
        self.acks, self.params, self.echo_type = {}, {}, echo_type
        self.received, self.bad = [], 0
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        next_hb = 0.0
        while not self.stop.is_set():
            if self.heartbeat_s and time.monotonic() >= next_hb:
                with self.lock:
                    self.conn.mav.heartbeat_send(*self.heartbeat)
                next_hb = time.monotonic() + self.heartbeat_s
            msg = self.conn.recv_match(blocking=True, timeout=0.01)
            if msg is not None:
                self._handle(msg)

    def send(self, msg):
        with self.lock:
            self.conn.mav.send(msg)

    def _handle(self, msg):
        kind = msg.get_type()
        if kind == 'BAD_DATA':
            self.bad += 1
            return
        self.received.append(msg)
        mav = self.conn.mav
        if kind == 'COMMAND_LONG' and self.acks.get(msg.command):
            for answer in self.acks[msg.command]:
                time.sleep(answer['delay_s'])
                for severity, text in answer['before']:
                    self.send(mav.statustext_encode(severity, text.encode()))
                self.send(mav.command_ack_encode(msg.command, answer['result'], 0, 0,
                                                 msg.get_srcSystem(), msg.get_srcComponent()))
                for severity, text in answer['after']:
                    self.send(mav.statustext_encode(severity, text.encode()))
        elif kind == 'PARAM_REQUEST_READ' and msg.param_id in self.params:
            value, ptype = self.params[msg.param_id]
            self.send(mav.param_value_encode(msg.param_id.encode(), value, ptype, 1, 0))
        elif kind == 'PARAM_SET':
            self.params[msg.param_id] = (msg.param_value, msg.param_type)
            ptype = self.echo_type or msg.param_type
            self.send(mav.param_value_encode(msg.param_id.encode(), msg.param_value, ptype, 1, 0))

    def of_type(self, kind):
        return [m for m in list(self.received) if m.get_type() == kind]

    def close(self):
        self.stop.set()
        self.thread.join(2.0)
        self.conn.close()


@pytest.fixture
def port():
    return free_port()


@pytest.fixture
def made():
    """Links and peers made in a test, closed at its end."""
    things = []
    yield things
    for thing in reversed(things):
        thing.close()


def open_link(made, port, log=None, **settings):
    link = Link(LinkConfig(url=f'udpin:127.0.0.1:{port}', **settings), log=log)
    made.append(link)
    return link.open(1.0)


def add_peer(made, port, **kwargs):
    peer = Peer(f'udpout:127.0.0.1:{port}', **kwargs)
    made.append(peer)
    return peer


def packer(system=1, component=1, key=None, link_id=0, timestamp=None):
    """A bare pymavlink MAVLink object to build raw frames with (signed if key)."""
    mav = D.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp or int((time.time() - 1420070400) * 1e5)
    return mav


def heartbeat_frame(mav, autopilot=3):
    return mav.heartbeat_encode(2, autopilot, 0, 0, 3).pack(mav)


class Collector:
    """on_message for tests: keeps every delivered message."""

    def __init__(self):
        self.messages = []

    def __call__(self, msg):
        self.messages.append(msg)

    def of_type(self, kind):
        return [m for m in list(self.messages) if m.get_type() == kind]


# --- configuration -------------------------------------------------------------------------

@pytest.mark.parametrize('url', ['udpin:0.0.0.0:14550', 'udp:0.0.0.0:14550', 'tcpin:0.0.0.0:5760',
                                 'udpin:192.168.1.10:14550', 'udpin::14550'])
def test_listening_on_a_network_address_needs_allow_remote(url):
    with pytest.raises(ConfigError, match='allow_remote=True'):
        LinkConfig(url=url).validate()
    LinkConfig(url=url, allow_remote=True).validate()


@pytest.mark.parametrize('url', ['udpin:127.0.0.1:14550', 'udpin:localhost:14550',
                                 'tcpin:127.0.0.2:5760', 'udpout:10.1.2.3:14550',
                                 'tcp:192.168.1.10:5760', '/dev/ttyACM0,921600', '/dev/ttyUSB0'])
def test_accepted_urls(url):
    LinkConfig(url=url).validate()


@pytest.mark.parametrize('url, reason', [
    ('ws:127.0.0.1:1', 'unsupported'), ('127.0.0.1:14550', 'unsupported'),
    ('udpin:127.0.0.1', 'PORT'), ('udpin:127.0.0.1:0', 'PORT'), ('tcp:h:70000', 'PORT'),
    ('udpin:::1:14550', 'IPv4 only'), ('udpout::14550', 'no host'),
    ('/dev/ttyACM0,fast', 'baud'), ('', 'url')])
def test_bad_urls(url, reason):
    with pytest.raises(ConfigError, match=reason):
        LinkConfig(url=url).validate()


@pytest.mark.parametrize('field, value', [
    ('source_system', 0), ('source_system', 256), ('source_component', 0),
    ('target_system', -1), ('target_component', 300), ('source_system', 1.0),
    ('source_system', True), ('heartbeat_hz', -1.0), ('heartbeat_hz', float('nan')),
    ('heartbeat_hz', 100.0), ('allow_unsigned', 1), ('signing_key_file', None)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        LinkConfig(**{field: value}).validate()
    with pytest.raises(ConfigError, match=field):
        Link(LinkConfig(**{field: value}))


def test_the_constructor_opens_nothing(port):
    link = Link(LinkConfig(url=f'udpin:127.0.0.1:{port}'))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', port))          # the port is still free
    with pytest.raises(LinkError, match='not open'):
        link.mav
    with pytest.raises(LinkError, match='not open'):
        link.wait_heartbeat(0.1)
    assert link.counters == dict.fromkeys(L.COUNTERS, 0)
    assert link.last_heartbeat is None and link.target == (0, 1)
    link.close()
    link.close()


# --- opening -------------------------------------------------------------------------------

def test_refused_tcp_connect_is_a_link_error():
    port = free_port(socket.SOCK_STREAM)
    link = Link(LinkConfig(url=f'tcp:127.0.0.1:{port}'))
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=f'tcp:127.0.0.1:{port}.*refused'):
        link.open(2.0)
    assert time.monotonic() - t0 < 1.0


def test_unanswered_tcp_connect_gives_up_within_the_timeout(made):
    # a listener whose accept queue is full drops SYNs: the connect hangs, as to a dead host
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    made.append(server)
    server.bind(('127.0.0.1', 0))
    server.listen(0)
    filler = socket.create_connection(server.getsockname())
    made.append(filler)
    url = 'tcp:127.0.0.1:%d' % server.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=f'{url}: cannot connect: no answer within 0.5 s'):
        Link(LinkConfig(url=url)).open(0.5)
    assert 0.45 < time.monotonic() - t0 < 1.0


def test_a_port_in_use_is_a_link_error(port, made):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', port))
        with pytest.raises(LinkError, match=f'udpin:127.0.0.1:{port}: cannot open: .*in use'):
            Link(LinkConfig(url=f'udpin:127.0.0.1:{port}')).open()
    open_link(made, port)
    # pymavlink binds with SO_REUSEADDR, so a second one would share the port silently
    with pytest.raises(LinkError, match='in use'):
        Link(LinkConfig(url=f'udpin:127.0.0.1:{port}')).open()


def test_serial_without_pyserial_or_device_is_a_link_error():
    with pytest.raises(LinkError, match='/dev/nonexistent-tty,57600'):
        Link(LinkConfig(url='/dev/nonexistent-tty,57600')).open(0.5)


def test_open_twice_is_an_error(port, made):
    link = open_link(made, port)
    with pytest.raises(LinkError, match='open'):
        link.open()


# --- heartbeats ----------------------------------------------------------------------------

def test_no_heartbeat_names_the_url(port, made):
    link = open_link(made, port)
    add_peer(made, port, autopilot=D.MAV_AUTOPILOT_INVALID, mav_type=D.MAV_TYPE_GCS)  # not one
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=f'no heartbeat from udpin:127.0.0.1:{port} within 0.4 s'):
        link.wait_heartbeat(0.4)
    assert 0.39 < time.monotonic() - t0 < 1.0
    assert link.target == (0, 1) and link.counters['foreign'] >= 3


@pytest.mark.parametrize('autopilot, name', [(3, 'ardupilot'), (12, 'px4'), (0, 'other')])
def test_heartbeat_flavour(port, made, autopilot, name):
    link = open_link(made, port)
    add_peer(made, port, system=7, component=1, autopilot=autopilot, mav_type=2,
             base_mode=D.MAV_MODE_FLAG_SAFETY_ARMED | 1, custom_mode=4)
    hb = link.wait_heartbeat(2.0)
    assert hb == L.Heartbeat(system=7, component=1, type=2, autopilot=name, base_mode=129,
                             custom_mode=4, system_status=D.MAV_STATE_STANDBY, armed=True)
    assert link.target == (7, 1)
    when, last = link.last_heartbeat
    assert last == hb and time.monotonic() - when < 0.5


def test_our_heartbeat(port, made):
    link = open_link(made, port, heartbeat_hz=10.0, target_system=1)
    peer = add_peer(made, port)
    link.wait_heartbeat(2.0)
    link.start(lambda msg: None)
    n0 = len(peer.of_type('HEARTBEAT'))
    time.sleep(1.0)
    ours = peer.of_type('HEARTBEAT')
    assert 8 <= len(ours) - n0 <= 12
    hb = ours[-1]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (255, 191)
    assert (hb.type, hb.autopilot, hb.base_mode, hb.system_status) == (
        D.MAV_TYPE_ONBOARD_CONTROLLER, D.MAV_AUTOPILOT_INVALID, 0, D.MAV_STATE_ACTIVE)


# --- commands and parameters ---------------------------------------------------------------

@pytest.mark.parametrize('started', [False, True])
def test_command_long_returns_the_ack_and_the_reason(port, made, started):
    link = open_link(made, port)
    peer = add_peer(made, port)
    # ArduPilot's order (measured on SITL): the reasons for a refusal follow the ack
    peer.acks[D.MAV_CMD_COMPONENT_ARM_DISARM] = [ack(
        D.MAV_RESULT_FAILED, before=[(INFO, 'EKF3 IMU0 initialised')],
        after=[(CRIT, 'Arm: Accels inconsistent'), (INFO, 'GPS 1: detected u-blox'),
               (CRIT, 'Arm: EKF attitude is bad')])]
    peer.acks[D.MAV_CMD_DO_SET_MODE] = [ack(D.MAV_RESULT_DENIED,
                                            before=[(CRIT, 'Arm: System not initialised')])]
    peer.acks[D.MAV_CMD_SET_MESSAGE_INTERVAL] = [ack(D.MAV_RESULT_ACCEPTED)]
    link.wait_heartbeat(2.0)
    seen = Collector()
    if started:
        link.start(seen)
    res = link.command_long(D.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
    assert res == L.CommandResult(D.MAV_CMD_COMPONENT_ARM_DISARM, D.MAV_RESULT_FAILED, 'FAILED',
                                  'Arm: Accels inconsistent; Arm: EKF attitude is bad')
    assert not res.accepted
    res = link.command_long(D.MAV_CMD_DO_SET_MODE, (1.0, 4.0))
    assert (res.result_name, res.text) == ('DENIED', 'Arm: System not initialised')
    t0 = time.monotonic()
    res = link.set_message_interval(D.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0)
    assert res.accepted and res.result_name == 'ACCEPTED' and res.text == ''
    assert time.monotonic() - t0 < L.REASON_GRACE_S     # no grace period after an acceptance
    cmd = peer.of_type('COMMAND_LONG')[-1]
    assert (cmd.param1, cmd.param2, cmd.target_system, cmd.target_component) == (31, 20000, 1, 1)
    if started:   # acks and texts still reach on_message
        assert wait_until(lambda: len(seen.of_type('COMMAND_ACK')) == 3)
        assert len(seen.of_type('STATUSTEXT')) == 5


def test_command_long_timeout_after_retries(port, made):
    link = open_link(made, port)
    peer = add_peer(made, port)
    link.wait_heartbeat(2.0)
    t0 = time.monotonic()
    res = link.command_long(D.MAV_CMD_DO_SET_MODE, (1.0, 4.0), timeout_s=0.2, retries=2)
    assert 0.55 < time.monotonic() - t0 < 1.0
    assert res == L.CommandResult(D.MAV_CMD_DO_SET_MODE, None, 'NO_ACK',
                                  'no COMMAND_ACK within 0.6 s')
    sent = peer.of_type('COMMAND_LONG')
    assert [m.confirmation for m in sent] == [0, 1, 2]


def test_acks_for_another_command_or_commander_are_not_ours(port, made):
    link = open_link(made, port)
    peer = add_peer(made, port)
    link.wait_heartbeat(2.0)

    def answer_wrongly():
        assert wait_until(lambda: peer.of_type('COMMAND_LONG'))
        peer.send(peer.conn.mav.command_ack_encode(D.MAV_CMD_NAV_LAND, 0, 0, 0, 255, 191))
        peer.send(peer.conn.mav.command_ack_encode(D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 254, 190))
    threading.Thread(target=answer_wrongly).start()
    res = link.command_long(D.MAV_CMD_NAV_TAKEOFF, timeout_s=0.3, retries=0)
    assert res.result is None and link.counters['accepted'] >= 3


def test_in_progress_keeps_waiting_without_resending(port, made):
    link = open_link(made, port)
    peer = add_peer(made, port)
    peer.acks[D.MAV_CMD_PREFLIGHT_CALIBRATION] = [
        ack(D.MAV_RESULT_IN_PROGRESS), ack(D.MAV_RESULT_IN_PROGRESS, delay_s=0.15),
        ack(D.MAV_RESULT_ACCEPTED, before=[(CRIT, 'Calibration done')], delay_s=0.15)]
    link.wait_heartbeat(2.0)
    t0 = time.monotonic()
    res = link.command_long(D.MAV_CMD_PREFLIGHT_CALIBRATION, timeout_s=0.2, retries=2)
    assert res.accepted and res.text == 'Calibration done'
    assert 0.28 < time.monotonic() - t0 < 0.6
    assert len(peer.of_type('COMMAND_LONG')) == 1


def test_param_read_and_set(port, made):
    link = open_link(made, port)
    peer = add_peer(made, port, echo_type=D.MAV_PARAM_TYPE_REAL32)
    peer.params['MOT_THST_HOVER'] = (0.39, D.MAV_PARAM_TYPE_REAL32)
    link.wait_heartbeat(2.0)
    assert link.param_read('MOT_THST_HOVER') == pytest.approx(0.39, abs=1e-7)
    assert link.param_set('GUID_OPTIONS', 8) == 8.0
    assert peer.params['GUID_OPTIONS'] == (8.0, D.MAV_PARAM_TYPE_REAL32)
    assert link.param_read('GUID_OPTIONS') == 8.0
    t0 = time.monotonic()
    assert link.param_read('NO_SUCH_PARAM', timeout_s=0.1, retries=2) is None
    assert 0.29 < time.monotonic() - t0 < 0.6
    assert len([m for m in peer.of_type('PARAM_REQUEST_READ')
                if m.param_id == 'NO_SUCH_PARAM']) == 3
    with pytest.raises(ConfigError, match='parameter name'):
        link.param_read('A_NAME_LONGER_THAN_16')


def test_px4_integer_parameters_are_bytewise(port, made):
    link = open_link(made, port)
    peer = add_peer(made, port, autopilot=D.MAV_AUTOPILOT_PX4)
    link.wait_heartbeat(2.0)
    link.start(lambda msg: None)
    assert link.param_set('MAV_SYS_ID', 7, param_type=D.MAV_PARAM_TYPE_INT32) == 7.0
    wire, ptype = peer.params['MAV_SYS_ID']
    assert ptype == D.MAV_PARAM_TYPE_INT32
    assert L.struct.pack('<f', wire) == (7).to_bytes(4, 'little')   # the int's bytes, not 7.0
    assert link.param_read('MAV_SYS_ID') == 7.0
    assert link.param_set('MPC_XY_P', 0.95) == pytest.approx(0.95)  # REAL32 stays a float
    with pytest.raises(ConfigError, match='does not fit'):
        link.param_set('MAV_TYPE', 300, param_type=D.MAV_PARAM_TYPE_UINT8)


def test_concurrent_commands_get_their_own_acks(port, made):
    link = open_link(made, port)
    peer = add_peer(made, port)
    peer.acks[D.MAV_CMD_NAV_TAKEOFF] = [ack(D.MAV_RESULT_DENIED, delay_s=0.1)]
    peer.acks[D.MAV_CMD_DO_SET_MODE] = [ack(D.MAV_RESULT_ACCEPTED)]
    link.wait_heartbeat(2.0)
    link.start(lambda msg: None)
    results = {}

    def run(cmd):
        results[cmd] = link.command_long(cmd, timeout_s=1.0, retries=0).result
    threads = [threading.Thread(target=run, args=(c,)) for c in peer.acks]
    threads += [threading.Thread(target=lambda: [link.send(link.mav.named_value_int_encode(
        0, b"n", i)) for i in range(50)]) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(3.0)
    assert results == {D.MAV_CMD_NAV_TAKEOFF: D.MAV_RESULT_DENIED,
                       D.MAV_CMD_DO_SET_MODE: D.MAV_RESULT_ACCEPTED}
    assert wait_until(lambda: len(peer.of_type("NAMED_VALUE_INT")) == 150)
    assert peer.bad == 0


# --- filtering and robustness ----------------------------------------------------------------

def test_other_systems_and_components_are_counted_not_delivered(port, made):
    link = open_link(made, port, target_system=1)
    seen = Collector()
    link.start(seen)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    made.append(sock)
    for system, component in ((1, 1), (2, 1), (1, 2), (1, 1)):
        mav = packer(system, component)
        sock.sendto(heartbeat_frame(mav), ('127.0.0.1', port))
        for i in range(5):
            sock.sendto(mav.named_value_int_encode(i, b'probe', system * 10 + component).pack(mav),
                        ('127.0.0.1', port))
    assert wait_until(lambda: link.counters['received'] == 24)
    c = link.counters
    assert (c['accepted'], c['foreign'], c['malformed']) == (12, 12, 0)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in seen.messages} == {(1, 1)}
    assert len(seen.of_type('NAMED_VALUE_INT')) == 10 and link.target == (1, 1)


def test_an_exception_in_on_message_is_counted_and_survived(port, made):
    lines = []
    link = open_link(made, port, target_system=1, log=lines.append)
    seen = []

    def on_message(msg):
        seen.append(msg)
        raise RuntimeError('bridge bug')
    link.start(on_message)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(3):
            sock.sendto(heartbeat_frame(packer()), ('127.0.0.1', port))
        assert wait_until(lambda: len(seen) == 3)
    assert link.counters['errors'] == 3
    assert len([s for s in lines if 'bridge bug' in s]) == 1     # rate-limited


class Fuzzer:
    """Bad datagrams from valid frames (seeded: the same every run), sent paced to a link."""

    def __init__(self, seed, mav, valid):
        self.rng, self.mav, self.valid = random.Random(seed), mav, valid
        self.marker = 0

    def garbage(self):
        return self.rng.randbytes(self.rng.randint(1, 280))

    def cut(self):
        f = self.rng.choice(self.valid)
        return f[:self.rng.randint(1, len(f) - 1)]

    def flip(self):
        f = bytearray(self.rng.choice(self.valid))
        for bit in self.rng.sample(range(8 * len(f)), self.rng.randint(1, 3)):  # distinct bits
            f[bit // 8] ^= 1 << bit % 8
        return bytes(f)

    def bad_crc(self):
        f = self.rng.choice(self.valid)
        return f[:-2] + bytes([f[-2] ^ self.rng.randint(1, 255), f[-1]])

    def send(self, sock, port, make, batches, link, seen):
        """Send batches of 100 ``make()`` datagrams, each followed by a marker message from
        the target that is waited for (so the socket buffer never overflows); return the
        change of the counters."""
        before = link.counters
        for _ in range(batches):
            for _ in range(100):
                sock.sendto(make(), ('127.0.0.1', port))
            self.marker += 1
            mark = self.mav.named_value_int_encode(self.marker, b'marker', self.marker)
            sock.sendto(mark.pack(self.mav), ('127.0.0.1', port))
            assert wait_until(lambda: any(m.value == self.marker
                                          for m in seen.of_type('NAMED_VALUE_INT')[-3:]))
        return {k: v - before[k] for k, v in link.counters.items()}


def sample_frames(mav):
    """Valid frames of a few messages (short and long payloads)."""
    return [mav.heartbeat_encode(2, 3, 89, 0, 3), mav.statustext_encode(4, b'text ' * 9),
            mav.attitude_quaternion_encode(1, 0.7, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, [0, 0, 0, 0]),
            mav.param_value_encode(b'MOT_THST_HOVER', 0.39, 9, 1348, 65535),
            mav.command_ack_encode(400, 4, 0, 0, 255, 191),
            mav.local_position_ned_encode(1, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)]


def balanced(counters):
    return counters['received'] == sum(counters[k] for k in (
        'accepted', 'foreign', 'malformed', 'unsigned_rejected', 'bad_signature'))


def test_fuzzing_the_udp_port(port, made):
    """10,000 bad datagrams: garbage, cut, bit-flipped and wrong-CRC frames of MAVLink 1 and 2."""
    lines = []
    link = open_link(made, port, target_system=1, log=lines.append)
    seen = Collector()
    link.start(seen)
    mav, other = packer(1, 1), packer(9, 9)
    valid = [m.pack(p, force_mavlink1=v1) for m in sample_frames(mav) for p in (mav, other)
             for v1 in (False, True)]
    fuzz = Fuzzer(20240611, mav, valid)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    made.append(sock)
    t0 = time.monotonic()
    delta = {kind: fuzz.send(sock, port, make, 25, link, seen) for kind, make in (
        ('garbage', fuzz.garbage), ('cut', fuzz.cut), ('flip', fuzz.flip),
        ('crc', fuzz.bad_crc))}
    elapsed = time.monotonic() - t0
    print(f'fuzz: 10,000 datagrams in {elapsed:.2f} s; {delta}')
    c = link.counters
    assert balanced(c) and c['errors'] == 0 and link.receiving
    # a cut frame and a frame with a wrong CRC are exactly one malformed each
    assert delta['cut']['malformed'] == delta['crc']['malformed'] == 2500
    assert delta['cut']['received'] == delta['crc']['received'] == 2500 + 25
    # every garbage or flipped datagram gives at least one malformed item
    assert delta['garbage']['malformed'] >= 2500 and delta['flip']['malformed'] >= 2500
    assert c['malformed'] >= 10000
    # markers aside, nothing passes (random bytes could hold a valid frame: p ~ 1e-5 each)
    assert c['accepted'] + c['foreign'] - 100 <= 2
    assert any('malformed' in s for s in lines) and len(lines) < 10    # rate-limited
    sock.sendto(heartbeat_frame(mav), ('127.0.0.1', port))
    assert wait_until(lambda: seen.messages[-1].get_type() == 'HEARTBEAT')
    assert elapsed < 10.0


def test_fuzzing_a_signing_link(tmp_path, port, made):
    """Cut and flipped *signed* frames: a flip in the signature block passes the CRC and is a
    bad signature; nothing is accepted."""
    link = open_link(made, port, target_system=1, signing_key_file=key_file(tmp_path, KEY))
    seen = Collector()
    link.start(seen)
    mav = packer(key=KEY)
    fuzz = Fuzzer(7, mav, [m.pack(mav) for m in sample_frames(mav)])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    made.append(sock)
    flip = fuzz.send(sock, port, fuzz.flip, 10, link, seen)
    cut = fuzz.send(sock, port, fuzz.cut, 5, link, seen)
    print(f'signed fuzz: flips {flip}, cuts {cut}')
    c = link.counters
    assert balanced(c) and c['errors'] == 0 and link.receiving
    assert (flip['accepted'], cut['accepted']) == (10, 5)          # the markers only
    assert flip['bad_signature'] > 50 and flip['malformed'] + flip['bad_signature'] >= 1000
    assert cut['malformed'] == 500


def test_a_frame_cut_at_the_end_of_a_datagram_does_not_swallow_the_next(port, made):
    link = open_link(made, port, target_system=1)
    seen = Collector()
    link.start(seen)
    frame = heartbeat_frame(packer())
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.sendto(frame[:5], ('127.0.0.1', port))
        sock.sendto(frame, ('127.0.0.1', port))
        sock.sendto(b'\x00garbage' + frame + frame, ('127.0.0.1', port))
        assert wait_until(lambda: len(seen.messages) == 3)
    c = link.counters
    assert (c['received'], c['accepted'], c['malformed']) == (5, 3, 2)


# --- signing -------------------------------------------------------------------------------

def key_file(tmp_path, content, name='key'):
    path = tmp_path / name
    path.write_bytes(content)
    path.chmod(0o600)
    return str(path)


def test_signed_traffic_flows_both_ways(tmp_path, port, made):
    hex_text = KEY.hex()
    path = key_file(tmp_path, f'  {hex_text[:32]}\n{hex_text[32:]}\n'.encode())
    assert L.load_signing_key(path) == KEY
    link = open_link(made, port, signing_key_file=path)
    peer = add_peer(made, port, key=KEY)
    peer.acks[D.MAV_CMD_COMPONENT_ARM_DISARM] = [ack(D.MAV_RESULT_ACCEPTED)]
    assert link.wait_heartbeat(2.0).autopilot == 'ardupilot'
    assert link.command_long(D.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)).accepted
    cmd = peer.of_type('COMMAND_LONG')[0]
    assert cmd.get_signed() and peer.bad == 0      # the peer refuses unsigned frames
    c = link.counters
    assert c['accepted'] >= 2 and c['unsigned_rejected'] == c['bad_signature'] == 0


def test_raw_32_byte_key_file(tmp_path, port, made):
    path = key_file(tmp_path, KEY)
    assert L.load_signing_key(path) == KEY
    link = open_link(made, port, signing_key_file=path)
    add_peer(made, port, key=KEY)
    link.wait_heartbeat(2.0)


@pytest.mark.parametrize('allow_unsigned', [False, True])
def test_unsigned_and_wrongly_signed_frames(tmp_path, port, made, allow_unsigned):
    link = open_link(made, port, target_system=1, signing_key_file=key_file(tmp_path, KEY),
                     allow_unsigned=allow_unsigned)
    seen = Collector()
    link.start(seen)
    good, unsigned, forged = packer(key=KEY), packer(), packer(key=OTHER_KEY)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for mav in (unsigned, forged, good) * 4:
            sock.sendto(heartbeat_frame(mav), ('127.0.0.1', port))
        v1 = unsigned.heartbeat_encode(2, 3, 0, 0, 3).pack(unsigned, force_mavlink1=True)
        sock.sendto(v1, ('127.0.0.1', port))       # MAVLink 1 cannot be signed at all
        assert wait_until(lambda: link.counters['received'] == 13)
    c = link.counters
    assert c['bad_signature'] == 4                 # never accepted, whatever allow_unsigned
    if allow_unsigned:
        assert (c['accepted'], c['unsigned_rejected']) == (9, 0)
    else:
        assert (c['accepted'], c['unsigned_rejected']) == (4, 5)
        assert all(m.get_signed() for m in seen.messages)


def test_replayed_signed_frame_is_refused(tmp_path, port, made):
    link = open_link(made, port, target_system=1, signing_key_file=key_file(tmp_path, KEY))
    link.start(lambda msg: None)
    frame = heartbeat_frame(packer(key=KEY))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.sendto(frame, ('127.0.0.1', port))
        sock.sendto(frame, ('127.0.0.1', port))
        assert wait_until(lambda: link.counters['received'] == 2)
    assert (link.counters['accepted'], link.counters['bad_signature']) == (1, 1)


def test_a_forged_future_timestamp_does_not_lock_out_the_autopilot(tmp_path, port, made):
    """pymavlink itself would store the forged frame's timestamp before checking its signature,
    so every genuine frame of that stream would then look replayed."""
    link = open_link(made, port, target_system=1, signing_key_file=key_file(tmp_path, KEY))
    link.start(lambda msg: None)
    now = int((time.time() - 1420070400) * 1e5)
    forged = packer(key=OTHER_KEY, timestamp=now + 10 ** 10)
    good = packer(key=KEY, timestamp=now)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.sendto(heartbeat_frame(forged), ('127.0.0.1', port))
        sock.sendto(heartbeat_frame(good), ('127.0.0.1', port))
        assert wait_until(lambda: link.counters['received'] == 2)
    assert (link.counters['accepted'], link.counters['bad_signature']) == (1, 1)


@pytest.mark.parametrize('content, reason', [
    (KEY.hex()[:63].encode(), '63 bytes that are not a key'),
    (b'zz' * 32, '64 bytes that are not a key'),
    (KEY[:31], '31 bytes'), (b'', '0 bytes'), (bytes(32), 'an all-zero key')],
    ids=['63-hex', 'not-hex', '31-raw', 'empty', 'zero'])
def test_malformed_key_files(tmp_path, port, content, reason):
    path = key_file(tmp_path, content)
    link = Link(LinkConfig(url=f'udpin:127.0.0.1:{port}', signing_key_file=path))
    with pytest.raises(ConfigError, match=f"signing_key_file '{path}': {reason}"):
        link.open()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', port))          # nothing was left open


def test_missing_and_unreadable_key_files(tmp_path, port):
    missing = str(tmp_path / 'missing.key')
    with pytest.raises(ConfigError, match=f"'{missing}': no such file"):
        Link(LinkConfig(url=f'udpin:127.0.0.1:{port}', signing_key_file=missing)).open()
    with pytest.raises(ConfigError, match='cannot read it'):
        Link(LinkConfig(url=f'udpin:127.0.0.1:{port}', signing_key_file=str(tmp_path))).open()


def test_a_key_file_others_can_read_is_reported(tmp_path, port, made):
    path = key_file(tmp_path, KEY)
    os.chmod(path, 0o644)
    lines = []
    open_link(made, port, signing_key_file=path, log=lines.append)
    assert any('chmod 600' in s for s in lines)


# --- TCP and closing -----------------------------------------------------------------------

def test_tcp_link_and_peer_disconnect(made):
    port = free_port(socket.SOCK_STREAM)
    peer = Peer(f'tcpin:127.0.0.1:{port}')
    made.append(peer)
    peer.acks[D.MAV_CMD_DO_SET_MODE] = [ack(D.MAV_RESULT_ACCEPTED)]
    lines = []
    link = Link(LinkConfig(url=f'tcp:127.0.0.1:{port}'), log=lines.append)
    made.append(link)
    link.open(1.0)
    assert link.wait_heartbeat(2.0).system == 1
    link.start(lambda msg: None)
    assert link.command_long(D.MAV_CMD_DO_SET_MODE, (1.0, 4.0)).accepted
    peer.close()
    assert wait_until(lambda: any('closed the TCP connection' in s for s in lines))
    time.sleep(0.3)
    assert link.counters['errors'] <= 1 and link.receiving


def test_close_is_quick_and_idempotent(port, made):
    link = open_link(made, port, heartbeat_hz=50.0)
    add_peer(made, port)
    link.wait_heartbeat(2.0)
    link.start(lambda msg: time.sleep(0.01))
    time.sleep(0.2)
    t0 = time.monotonic()
    link.close()
    assert time.monotonic() - t0 < 1.0
    assert not link.receiving
    link.close()
    with pytest.raises(LinkError, match='closed'):
        link.send(None)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', port))          # the socket is gone


def test_close_wakes_a_waiting_call(port, made):
    link = open_link(made, port, target_system=1)
    link.start(lambda msg: None)
    errors = []

    def wait():
        try:
            link.param_read('X', timeout_s=5.0, retries=0)
        except LinkError as exc:
            errors.append(exc)
    t = threading.Thread(target=wait)
    t.start()
    time.sleep(0.1)
    link.close()
    t.join(1.0)
    assert not t.is_alive() and 'closed' in str(errors[0])


# --- the real ArduPilot ----------------------------------------------------------------------

def test_against_ardupilot_sitl(tmp_path, made):
    exe = os.environ.get('ARDUPILOT_SITL', '')
    defaults = os.environ.get('ARDUPILOT_DEFAULTS', '')
    if not (exe and os.access(exe, os.X_OK)):
        pytest.skip('ARDUPILOT_SITL does not name an executable ArduPilot SITL binary')
    if not os.path.isfile(defaults):
        pytest.skip('ARDUPILOT_DEFAULTS does not name the defaults file (copter.parm)')
    port = free_port()
    link = open_link(made, port)        # listening before SITL starts sending
    cmd = [exe, '--model', 'quad', '--speedup', '1', '-I0', '-w', '--defaults', defaults,
           '--serial0', f'udpclient:127.0.0.1:{port}']
    cmd += [arg for n in (1, 2, 5, 6, 7, 8) for arg in (f'--serial{n}', 'none')]
    out = open(tmp_path / 'sitl.log', 'wb')
    sitl = subprocess.Popen(cmd, cwd=tmp_path, stdout=out, stderr=subprocess.STDOUT)
    try:
        hb = link.wait_heartbeat(30.0)
        assert (hb.autopilot, hb.type, hb.armed) == ('ardupilot', D.MAV_TYPE_QUADROTOR, False)
        assert link.param_read('MOT_THST_HOVER', timeout_s=1.0, retries=5) == pytest.approx(
            0.39, abs=1e-6)
        res = link.set_message_interval(D.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0)
        assert res.accepted, res
        seen = Collector()
        link.start(seen)
        # acknowledged at once, but streamed only from "ArduPilot Ready" (~2.5 s after start)
        assert wait_until(lambda: len(seen.of_type('ATTITUDE_QUATERNION')) >= 5, 10.0)
        n0 = len(seen.of_type('ATTITUDE_QUATERNION'))
        time.sleep(1.0)
        att = seen.of_type('ATTITUDE_QUATERNION')
        assert 40 <= len(att) - n0 <= 70           # 50 Hz (a little more is normal)
        q = frames.attitude_quaternion_to_enu_flu(att[-1].q1, att[-1].q2, att[-1].q3,
                                                  att[-1].q4, 0.0, 0.0, 0.0)[:4]
        assert frames.tilt_angle(*q) < 0.1           # standing level on the ground
        arm = link.command_long(D.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
        assert arm.result == D.MAV_RESULT_FAILED and arm.text.startswith('Arm: '), arm
        c = link.counters
        assert c['foreign'] == 0 and c['errors'] == 0 and c['bad_signature'] == 0
        # signing with the real autopilot: hand it the key, then talk signed only
        timestamp = int((time.time() - 1420070400) * 1e5)
        link.send(link.mav.setup_signing_encode(hb.system, hb.component, list(KEY), timestamp))
        time.sleep(0.3)
        link.close()
        signed = open_link(made, port, signing_key_file=key_file(tmp_path, KEY, 'sitl.key'))
        assert signed.wait_heartbeat(5.0).autopilot == 'ardupilot'
        assert signed.param_read('MOT_THST_HOVER') == pytest.approx(0.39, abs=1e-6)
        c = signed.counters
        assert c['accepted'] >= 2 and c['unsigned_rejected'] == c['bad_signature'] == 0
    finally:
        sitl.send_signal(signal.SIGTERM)
        try:
            # exit 0 once booted; SIGTERM in its first seconds kills it before its handler exists
            assert sitl.wait(10.0) in (0, -signal.SIGTERM)
        finally:
            if sitl.poll() is None:
                sitl.kill()
            out.close()
