"""A thread-safe MAVLink link to one autopilot (PX4 or ArduPilot) on pymavlink.

``Link(config)`` opens nothing; ``open()`` opens the transport (UDP, TCP or serial, any pymavlink
URL of the supported kinds) and loads the signing key; ``wait_heartbeat()`` finds the autopilot;
``start(on_message)`` runs a receive thread (every accepted message goes to ``on_message``) and
a heartbeat thread. ``send``, ``command_long``, ``set_message_interval``, ``param_read`` and
``param_set`` may be called from any thread, before or after ``start``.

What the receive path does with each frame, in this order (every frame ends in one counter):

1. pymavlink's robust parser, fed one UDP datagram at a time (a frame cut short at the end of a
   datagram is dropped there, not glued to the next datagram); garbage, bad CRCs, bad lengths,
   unknown message ids and truncated frames -> ``malformed``;
2. with a signing key: unsigned frames -> ``unsigned_rejected`` (unless ``allow_unsigned``),
   signed frames with a wrong signature or a replayed timestamp -> ``bad_signature`` (always);
3. frames from any (system, component) other than the target's -> ``foreign``;
4. the rest -> ``accepted``: routed to waiting ``command_long`` / ``param_*`` / ``wait_heartbeat``
   calls and passed to ``on_message``.

Only the target's own component is accepted, COMMAND_ACK, PARAM_VALUE and STATUSTEXT included:
ArduPilot 4.7 SITL sends all of them from the autopilot component 1 (measured); PX4 is expected
to do the same (not measured here). Transport read errors and exceptions raised by
``on_message`` are counted in ``errors`` and logged (rate-limited); the receive thread goes on.
Duplicates are not filtered (streams can arrive faster than requested; de-duplicate by
``time_boot_ms`` downstream).
"""

import os

# pymavlink picks its wire protocol and default dialect when first imported
os.environ.setdefault('MAVLINK20', '1')
os.environ.setdefault('MAVLINK_DIALECT', 'ardupilotmega')

import collections  # noqa: E402
import contextlib  # noqa: E402
import hashlib  # noqa: E402
import hmac  # noqa: E402
import ipaddress  # noqa: E402
import math  # noqa: E402
import select  # noqa: E402
import socket  # noqa: E402
import stat  # noqa: E402
import struct  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as dialect  # noqa: E402

from quad_fntsmc.errors import ConfigError, LinkError  # noqa: E402

COUNTERS = ('received', 'accepted', 'foreign', 'malformed', 'unsigned_rejected',
            'bad_signature', 'sent', 'errors')
"""Keys of ``Link.counters``; ``received`` is the sum of the next five."""

AUTOPILOT_NAMES = {dialect.MAV_AUTOPILOT_ARDUPILOTMEGA: 'ardupilot',
                   dialect.MAV_AUTOPILOT_PX4: 'px4'}
"""``Heartbeat.autopilot`` by MAV_AUTOPILOT id; any other id is 'other'."""
LOOPBACK_NAMES = ('localhost',)
REASON_GRACE_S = 0.1
"""How long after a refusing COMMAND_ACK its STATUSTEXT reasons are still collected [s]."""
LOG_INTERVAL_S = 5.0
"""At most one log line per kind of receive problem per this many seconds."""

_READ_SIZE = 4096
_POLL_S = 0.1
_INVALID_SIGNATURE = 'Invalid signature'   # pymavlink's MAVError text, kept in BAD_DATA.reason
_NEW_STREAM_SLACK = 6_000_000              # 60 s in signing-timestamp units (10 us)
_INT_PARAM_FORMATS = {dialect.MAV_PARAM_TYPE_UINT8: '<B', dialect.MAV_PARAM_TYPE_INT8: '<b',
                      dialect.MAV_PARAM_TYPE_UINT16: '<H', dialect.MAV_PARAM_TYPE_INT16: '<h',
                      dialect.MAV_PARAM_TYPE_UINT32: '<I', dialect.MAV_PARAM_TYPE_INT32: '<i'}


# ---------------------------------------------------------------------------------------------
# Settings


@dataclass(frozen=True)
class LinkConfig:
    """Settings of one link; check them with ``validate()`` (``Link`` does).

    url: a pymavlink URL: ``udpin:HOST:PORT`` (listen), ``udp:HOST:PORT`` (listens too),
        ``udpout:HOST:PORT``, ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen), or a
        serial device ``/dev/NAME[,BAUD]`` (needs pyserial). IPv4 only (pymavlink's sockets).
    source_system, source_component: our ids, 1..255 (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    target_system, target_component: the autopilot's ids, 0..255; 0 = take them from the first
        autopilot heartbeat.
    signing_key_file: '' = no MAVLink 2 signing; else a file holding 64 hex characters
        (whitespace allowed) or exactly 32 raw bytes.
    allow_unsigned: with signing, also accept unsigned frames (wrong signatures never are).
    allow_remote: allow listening on an address other than the loopback.
    heartbeat_hz: our HEARTBEAT rate [Hz], 0..50; 0 sends none.
    """

    url: str = 'udpin:127.0.0.1:14550'
    source_system: int = 255
    source_component: int = 191
    target_system: int = 0
    target_component: int = 1
    signing_key_file: str = ''
    allow_unsigned: bool = False
    allow_remote: bool = False
    heartbeat_hz: float = 1.0

    def validate(self):
        """Raise ``ConfigError`` naming the first bad field and why; return None when all good."""
        for name, lo in (('source_system', 1), ('source_component', 1), ('target_system', 0),
                         ('target_component', 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= 255:
                msg = f'{name}: expected an integer in {lo}..255, got {value!r}'
                raise ConfigError(msg)
        hz = self.heartbeat_hz
        if not isinstance(hz, (int, float)) or not (math.isfinite(hz) and 0.0 <= hz <= 50.0):
            msg = f'heartbeat_hz: expected 0..50 Hz (0 = no heartbeat), got {hz!r}'
            raise ConfigError(msg)
        for name in ('allow_unsigned', 'allow_remote'):
            if not isinstance(getattr(self, name), bool):
                msg = f'{name}: expected True or False, got {getattr(self, name)!r}'
                raise ConfigError(msg)
        if not isinstance(self.signing_key_file, str):
            msg = f'signing_key_file: expected a path or \'\', got {self.signing_key_file!r}'
            raise ConfigError(msg)
        kind, host, _ = parse_url(self.url)
        if kind in ('udpin', 'tcpin') and not self.allow_remote and not _is_loopback(host):
            msg = (f'url {self.url!r} listens on {host or "every interface"}, which other machines '
                   'can reach; listen on 127.0.0.1, or set allow_remote=True to accept MAVLink '
                   'from the network')
            raise ConfigError(msg)


def parse_url(url):
    """``(kind, host, port)`` of a link URL; kind is udpin, udpout, tcp, tcpin or serial.

    ``udp:`` is reported as ``udpin`` (pymavlink listens on it). For serial, host is the device
    and port the baud rate. Raises ``ConfigError`` for anything else.
    """
    if not isinstance(url, str) or not url:
        msg = f'url: expected a pymavlink URL such as udpin:127.0.0.1:14550, got {url!r}'
        raise ConfigError(msg)
    if url.startswith('/'):
        return ('serial', *_serial_parts(url))
    scheme, _, rest = url.partition(':')
    kind = {'udpin': 'udpin', 'udp': 'udpin', 'udpout': 'udpout', 'tcp': 'tcp',
            'tcpin': 'tcpin'}.get(scheme)
    if kind is None or not rest:
        msg = (f'url {url!r}: unsupported; use udpin:HOST:PORT, udp:HOST:PORT, udpout:HOST:PORT, '
               'tcp:HOST:PORT, tcpin:HOST:PORT or a serial device /dev/NAME[,BAUD]')
        raise ConfigError(msg)
    host, sep, port_text = rest.rpartition(':')
    if not sep or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        msg = f'url {url!r}: expected {scheme}:HOST:PORT with a port in 1..65535'
        raise ConfigError(msg)
    if ':' in host or host.startswith('['):
        msg = f'url {url!r}: pymavlink\'s UDP/TCP sockets are IPv4 only; use e.g. 127.0.0.1'
        raise ConfigError(msg)
    if not host and kind in ('udpout', 'tcp'):
        msg = f'url {url!r}: no host to send to'
        raise ConfigError(msg)
    return kind, host, int(port_text)


def _serial_parts(url):
    device, sep, baud = url.partition(',')
    if sep and (not baud.isdigit() or int(baud) <= 0):
        msg = f'url {url!r}: expected /dev/NAME,BAUD with a positive integer baud rate'
        raise ConfigError(msg)
    return device, int(baud) if sep else 115200


def _is_loopback(host):
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_signing_key(path):
    """The 32-byte MAVLink 2 signing key in file ``path``.

    The file holds 64 hex characters (whitespace anywhere is ignored) or exactly 32 raw bytes.
    A missing, unreadable, malformed or all-zero key raises ``ConfigError`` naming the file.
    """
    try:
        with open(path, 'rb') as f:
            data = f.read()
    except FileNotFoundError:
        msg = f'signing_key_file {path!r}: no such file'
        raise ConfigError(msg) from None
    except OSError as exc:
        msg = f'signing_key_file {path!r}: cannot read it ({exc.strerror or exc})'
        raise ConfigError(msg) from None
    key = data if len(data) == 32 else _hex_key(data)
    if key is None:
        msg = (f'signing_key_file {path!r}: {len(data)} bytes that are not a key; expected 64 '
               'hex characters (whitespace allowed) or exactly 32 raw bytes')
        raise ConfigError(msg)
    if not any(key):
        msg = f'signing_key_file {path!r}: an all-zero key means "signing off" in MAVLink'
        raise ConfigError(msg)
    return key


def _hex_key(data):
    text = b''.join(data.split())
    if len(text) != 64:
        return None
    try:
        return bytes.fromhex(text.decode('ascii'))
    except ValueError:   # UnicodeDecodeError is a ValueError too
        return None


# ---------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True)
class Heartbeat:
    """An autopilot HEARTBEAT: ids, MAV_TYPE, flavour ('ardupilot' | 'px4' | 'other'), modes."""

    system: int
    component: int
    type: int
    autopilot: str
    base_mode: int
    custom_mode: int
    system_status: int
    armed: bool


@dataclass(frozen=True)
class CommandResult:
    """Outcome of a COMMAND_LONG: the MAV_RESULT (None = no final ack) and the reason text.

    text: the reasons the target gave in STATUSTEXT (severity WARNING or worse) from the send
    until ``REASON_GRACE_S`` after a refusing ack, joined with '; ' (e.g. ArduPilot's
    "Arm: Accels inconsistent; Arm: EKF attitude is bad"), '' if none; on a timeout it says so.
    ArduPilot sends most refusal reasons just *after* the COMMAND_ACK, hence the grace period.
    """

    command: int
    result: int | None
    result_name: str
    text: str

    @property
    def accepted(self):
        """True when the autopilot acknowledged with MAV_RESULT_ACCEPTED."""
        return self.result == dialect.MAV_RESULT_ACCEPTED


def _command_result(command, result, text):
    if result is None:
        name = 'NO_ACK'
    else:
        entry = dialect.enums['MAV_RESULT'].get(result)
        name = entry.name.removeprefix('MAV_RESULT_') if entry else f'UNKNOWN_{result}'
    return CommandResult(command, result, name, text)


def _heartbeat_of(msg):
    return Heartbeat(system=msg.get_srcSystem(), component=msg.get_srcComponent(), type=msg.type,
                     autopilot=AUTOPILOT_NAMES.get(msg.autopilot, 'other'),
                     base_mode=msg.base_mode, custom_mode=msg.custom_mode,
                     system_status=msg.system_status,
                     armed=bool(msg.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED))


def _is_autopilot_heartbeat(msg):
    return msg.get_type() == 'HEARTBEAT' and msg.autopilot != dialect.MAV_AUTOPILOT_INVALID


def _text_of(msg):
    text = msg.text
    return text.decode('utf-8', 'replace') if isinstance(text, bytes) else text


# ---------------------------------------------------------------------------------------------
# Transport details pymavlink gets wrong for us


class _TcpClient(mavutil.mavtcp):
    """pymavlink's TCP client with a connect timeout and no print/auto-reconnect on EOF."""

    def __init__(self, address, timeout_s, **kwargs):
        self._connect_timeout_s = timeout_s
        self.eof = False
        super().__init__(address, autoreconnect=False, retries=1, **kwargs)

    def do_connect(self):
        # pymavlink's connect has no timeout and sleeps 1 s between retries
        self.port = socket.create_connection(self.destination_addr,
                                             timeout=self._connect_timeout_s)
        self.port.setblocking(False)
        self.port.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        mavutil.set_close_on_exec(self.port.fileno())

    def handle_eof(self):
        self.eof = True

    def handle_disconnect(self):
        self.eof = True


def _verify_signature(signing, msgbuf, src_system, src_component):
    """MAVLink 2 signature check, replacing pymavlink's ``MAVLink.check_signature``.

    pymavlink stores a stream's timestamp *before* comparing the signature, so one forged frame
    with a far-future timestamp makes every genuine frame of that (link id, system, component)
    look replayed. Here the HMAC is checked first; then the timestamp must exceed the stream's
    last one, or for a new stream be at most 60 s older than ours (the MAVLink rule).
    """
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    timestamp = int.from_bytes(msgbuf[-12:-6], 'little')
    stream = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    fresh = timestamp > last if last is not None else (
        timestamp + _NEW_STREAM_SLACK >= signing.timestamp)
    if fresh:
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
    return fresh


def _reset_parser(mav):
    """Drop whatever partial frame pymavlink's parser holds (its own start-up state)."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = dialect.HEADER_LEN_V1 + 2


def _stderr_log(text):
    print(f'quad-fntsmc mavlink: {text}', file=sys.stderr, flush=True)


class _Waiter:
    """Messages of some types (and passing ``accept``) routed to one waiting call."""

    __slots__ = ('types', 'accept', 'items')

    def __init__(self, types, accept):
        self.types = types
        self.accept = accept
        self.items = collections.deque()


# ---------------------------------------------------------------------------------------------
# The link


class Link:
    """One MAVLink connection to one autopilot; every public method is thread-safe.

    ``log`` is a callable taking one line of text (e.g. a ROS logger's ``warning``); the default
    prints to stderr. Receive problems are logged at most once per ``LOG_INTERVAL_S`` per kind.
    """

    def __init__(self, config, log=None):
        config.validate()
        self.config = config
        self._kind = parse_url(config.url)[0]
        self._log = log or _stderr_log
        self._conn = None
        self._signing = None
        self._sig_failed = False
        self._mav_lock = threading.Lock()   # pymavlink's MAVLink object: seq, signing, parser
        self._rx_lock = threading.Lock()    # one reader of the transport at a time
        self._cond = threading.Condition()  # counters, target, waiters, last heartbeat
        self._counters = dict.fromkeys(COUNTERS, 0)
        self._target = (config.target_system, config.target_component)
        self._waiters = []
        self._last_heartbeat = None
        self._on_message = None
        self._threads = []
        self._stop = threading.Event()
        self._closed = False
        self._log_state = {}

    # --- state ---------------------------------------------------------------------------

    @property
    def mav(self):
        """pymavlink's MAVLink object, for ``link.mav.<name>_encode(...)`` only (then ``send``).

        Its ``*_send`` methods bypass the link's lock: do not call them.
        """
        return self._require_open().mav

    @property
    def target(self):
        """``(system, component)`` of the autopilot; 0 = not known yet."""
        with self._cond:
            return self._target

    @property
    def counters(self):
        """A snapshot ``{name: count}`` of ``COUNTERS`` (see the module docstring).

        received: frames (and garbage runs) the parser produced, = accepted + foreign +
        malformed + unsigned_rejected + bad_signature; sent: messages handed to the transport;
        errors: transport read errors and exceptions raised by ``on_message``.
        """
        with self._cond:
            return dict(self._counters)

    @property
    def receiving(self):
        """True while the receive thread runs (after ``start``, until ``close``)."""
        return self._rx_running()

    @property
    def last_heartbeat(self):
        """``(time.monotonic() of arrival, Heartbeat)`` of the target's last one, or None."""
        with self._cond:
            return self._last_heartbeat

    # --- opening and closing -------------------------------------------------------------

    def open(self, timeout_s=5.0):
        """Open the transport and load the signing key; return self.

        A refused or timed-out TCP connect (within ``timeout_s`` [s]), an unusable serial device
        or an address that cannot be bound raises ``LinkError`` naming the URL and the reason;
        a bad key file raises ``ConfigError``.
        """
        if self._closed or self._conn is not None:
            state = 'closed' if self._closed else 'already open'
            msg = f'{self.config.url}: open() on a link that is {state}'
            raise LinkError(msg)
        key = self._load_key() if self.config.signing_key_file else None
        conn = self._connect(timeout_s)
        mav = dialect.MAVLink(conn, srcSystem=self.config.source_system,
                              srcComponent=self.config.source_component)
        mav.robust_parsing = True
        # our own MAVLink 2 ardupilotmega object whatever dialect pymavlink was loaded with;
        # first_byte False stops pymavlink replacing it (and its signing state) on a 0xFD byte
        conn.mav, conn.first_byte = mav, False
        if key is not None:
            conn.setup_signing(key, sign_outgoing=True,
                               allow_unsigned_callback=self._allow_unsigned)
            mav.check_signature = self._check_signature
            self._signing = mav.signing
        self._conn = conn
        return self

    def _load_key(self):
        path = self.config.signing_key_file
        key = load_signing_key(path)
        with contextlib.suppress(OSError):
            if os.stat(path).st_mode & (stat.S_IRWXG | stat.S_IRWXO):
                self._log(f'signing key file {path} is accessible to other users (chmod 600 it)')
        return key

    def _connect(self, timeout_s):
        url = self.config.url
        kind, host, port = parse_url(url)
        ids = {'source_system': self.config.source_system,
               'source_component': self.config.source_component}
        try:
            if kind == 'udpin':
                _probe_udp_bind(host, port)
                return mavutil.mavudp(f'{host}:{port}', input=True, **ids)
            if kind == 'udpout':
                return mavutil.mavudp(f'{socket.gethostbyname(host)}:{port}', input=False, **ids)
            if kind == 'tcp':
                return _TcpClient(f'{host}:{port}', timeout_s, **ids)
            if kind == 'tcpin':
                return mavutil.mavtcpin(f'{host}:{port}', **ids)
            return mavutil.mavserial(host, baud=port, **ids)
        except ModuleNotFoundError as exc:
            msg = f'{url}: serial links need pyserial ({exc}); pip install pyserial'
            raise LinkError(msg) from None
        except TimeoutError:
            msg = f'{url}: cannot connect: no answer within {timeout_s:g} s'
            raise LinkError(msg) from None
        except (OSError, ValueError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            msg = f'{url}: cannot open: {reason}'
            raise LinkError(msg) from None

    def start(self, on_message):
        """Start the receive thread (``on_message(msg)`` per accepted message, called from it)
        and the heartbeat thread. Messages read before ``start`` are not passed on."""
        self._require_open()
        if self._threads:
            msg = f'{self.config.url}: start() called twice'
            raise LinkError(msg)
        self._on_message = on_message
        self._threads = [threading.Thread(target=self._rx_loop, daemon=True,
                                          name=f'mavlink-rx {self.config.url}')]
        if self.config.heartbeat_hz > 0:
            self._threads.append(threading.Thread(target=self._heartbeat_loop, daemon=True,
                                                  name=f'mavlink-hb {self.config.url}'))
        for thread in self._threads:
            thread.start()

    def close(self):
        """Stop the threads and close the transport; idempotent, returns within about 1 s."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        self._stop.set()
        deadline = time.monotonic() + 0.8
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(max(0.0, deadline - time.monotonic()))
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(Exception):
                conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    def _require_open(self):
        conn = self._conn
        if conn is None:
            state = 'closed' if self._closed else 'not open (call open() first)'
            msg = f'{self.config.url}: link {state}'
            raise LinkError(msg)
        return conn

    def _rx_running(self):
        return bool(self._threads) and self._threads[0].is_alive() and not self._stop.is_set()

    # --- sending -------------------------------------------------------------------------

    def send(self, msg):
        """Send a pymavlink message object (``link.mav.<name>_encode(...)``), signed if signing."""
        conn = self._require_open()
        with self._mav_lock:
            conn.mav.send(msg)
        with self._cond:
            self._counters['sent'] += 1

    def _send_heartbeat(self):
        self.send(self.mav.heartbeat_encode(dialect.MAV_TYPE_ONBOARD_CONTROLLER,
                                            dialect.MAV_AUTOPILOT_INVALID, 0, 0,
                                            dialect.MAV_STATE_ACTIVE))

    def _heartbeat_loop(self):
        period = 1.0 / self.config.heartbeat_hz
        next_time = time.monotonic()
        while not self._stop.is_set():
            try:
                self._send_heartbeat()
            except Exception as exc:   # a closed or broken transport: keep trying until close()
                self._log_limited('heartbeat', f'sending the heartbeat failed: {exc!r}')
            next_time += period
            now = time.monotonic()
            if next_time < now:        # after a stall, do not send a burst to catch up
                next_time = now + period
            self._stop.wait(next_time - now)

    # --- receiving -----------------------------------------------------------------------

    def _rx_loop(self):
        while not self._stop.is_set():
            try:
                with self._rx_lock:
                    data = self._read(_POLL_S)
                    accepted = self._process(data) if data else ()
                if data is None:
                    self._stop.wait(_POLL_S)
                for msg in accepted:
                    self._deliver(msg)
            except Exception as exc:   # the thread must outlive anything the transport does
                if self._stop.is_set():    # close() pulled the transport away: expected
                    return
                self._count_error('read', f'receive error: {exc!r}')
                self._stop.wait(0.01)

    def _deliver(self, msg):
        try:
            self._on_message(msg)
        except Exception as exc:
            self._count_error('on_message', f'on_message raised {exc!r} for {msg.get_type()}')

    def _read(self, timeout_s):
        """Bytes from the transport ('' if none within timeout_s; None if the link is gone)."""
        conn = self._conn
        if conn is None or self._kind == 'tcp' and conn.eof:
            return None
        ready, _, _ = select.select([conn.fd], [], [], timeout_s)
        if not ready:
            return b''
        had_client = self._kind == 'tcpin' and conn.port is not None
        data = conn.recv(_READ_SIZE)
        if self._kind == 'tcp' and conn.eof:
            self._log(f'{self.config.url}: the autopilot closed the TCP connection')
        elif had_client and not data:          # pymavlink's tcpin does not notice an EOF
            conn.port.close()
            conn.port, conn.fd = None, conn.listen.fileno()
            self._log(f'{self.config.url}: the TCP client disconnected; listening again')
        return data

    def _pump(self, timeout_s):
        """Read and process once, for waiting calls while no receive thread runs."""
        try:
            with self._rx_lock:
                data = self._read(timeout_s)
                if data:
                    self._process(data)
        except Exception as exc:
            if self._closed:
                return
            self._count_error('read', f'receive error: {exc!r}')
            data = None
        if data is None:
            time.sleep(timeout_s)

    def _process(self, data):
        """Parse ``data``, count every frame, route the accepted ones; return those."""
        conn = self._conn
        trouble = None
        with self._mav_lock:
            try:
                frames = conn.mav.parse_buffer(data) or []
            except Exception as exc:  # robust parsing should not raise; never trust that
                frames, trouble = [], f'the parser raised {exc!r}'
                _reset_parser(conn.mav)
            if self._kind in ('udpin', 'udpout') and conn.mav.buf_len() > 0:
                trouble = trouble or 'truncated'
                _reset_parser(conn.mav)   # a datagram holds whole frames: drop the rest
        accepted = []
        with self._cond:
            for msg in frames:
                verdict = self._classify(msg)
                self._counters['received'] += 1
                self._counters[verdict] += 1
                if verdict == 'accepted':
                    accepted.append(msg)
                    self._route(msg)
                elif verdict == 'malformed':
                    self._log_limited('malformed', f'malformed MAVLink data: {_bad_reason(msg)}')
            if trouble is not None:
                self._counters['received'] += 1
                self._counters['malformed'] += 1
                self._log_limited('malformed', f'malformed MAVLink data: {trouble}')
            if accepted:
                self._cond.notify_all()
        return accepted

    def _classify(self, msg):
        """The counter a parsed frame belongs in (called with ``_cond`` held)."""
        msg_id = msg.get_msgId()
        if msg_id == dialect.MAVLINK_MSG_ID_BAD_DATA:
            if msg.reason == _INVALID_SIGNATURE:
                data = msg.data
                signed = (len(data) > 2 and data[0] == dialect.PROTOCOL_MARKER_V2
                          and data[2] & dialect.MAVLINK_IFLAG_SIGNED)
                return 'bad_signature' if signed else 'unsigned_rejected'
            return 'malformed'
        if msg_id < 0:                     # UNKNOWN_<id>: not in the dialect, CRC not checkable
            return 'malformed'
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        system, component = self._target
        if (system == 0 or component == 0) and _is_autopilot_heartbeat(msg) and \
                system in (0, source[0]) and component in (0, source[1]):
            self._target = source          # the first autopilot heartbeat fixes the target
        if source != self._target:
            return 'foreign'
        if _is_autopilot_heartbeat(msg):
            self._last_heartbeat = (time.monotonic(), _heartbeat_of(msg))
        return 'accepted'

    def _route(self, msg):
        kind = msg.get_type()
        for waiter in self._waiters:
            if kind in waiter.types and (waiter.accept is None or waiter.accept(msg)):
                waiter.items.append(msg)

    def _allow_unsigned(self, mav, msg_id):
        # pymavlink asks this for unsigned frames and for signed ones that failed the check
        failed, self._sig_failed = self._sig_failed, False
        return self.config.allow_unsigned and not failed

    def _check_signature(self, msgbuf, src_system, src_component):
        ok = _verify_signature(self._signing, msgbuf, src_system, src_component)
        self._sig_failed = not ok
        return ok

    def _count_error(self, kind, text):
        with self._cond:
            self._counters['errors'] += 1
        self._log_limited(kind, text)

    def _log_limited(self, kind, text):
        now = time.monotonic()
        last, suppressed = self._log_state.get(kind, (-math.inf, 0))
        if now - last < LOG_INTERVAL_S:
            self._log_state[kind] = (last, suppressed + 1)
            return
        self._log_state[kind] = (now, 0)
        more = f' ({suppressed} more since the last report)' if suppressed else ''
        with contextlib.suppress(Exception):
            self._log(f'{self.config.url}: {text}{more}')

    # --- waiting for answers -------------------------------------------------------------

    @contextlib.contextmanager
    def _waiting(self, types, accept=None):
        """Register a waiter (before sending, so no answer is missed); unregister on exit."""
        waiter = _Waiter(frozenset(types), accept)
        with self._cond:
            self._waiters.append(waiter)
        try:
            yield waiter
        finally:
            with self._cond:
                self._waiters.remove(waiter)

    def _next(self, waiter, deadline):
        """The waiter's next message, or None at ``deadline`` (time.monotonic()) [s]."""
        while True:
            with self._cond:
                if self._closed:
                    msg = f'{self.config.url}: link closed while waiting'
                    raise LinkError(msg)
                if waiter.items:
                    return waiter.items.popleft()
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                if self._rx_running():
                    self._cond.wait(min(remaining, _POLL_S))
                    continue
            self._pump(min(remaining, 0.05))

    def _require_target(self):
        with self._cond:
            system, component = self._target
        if system == 0 or component == 0:
            msg = (f'{self.config.url}: target system/component unknown; call wait_heartbeat() '
                   'first or set target_system and target_component')
            raise LinkError(msg)
        return system, component

    def wait_heartbeat(self, timeout_s=5.0):
        """Wait for the next HEARTBEAT of an autopilot (the target, once known) -> ``Heartbeat``.

        Until the receive thread runs, sends our own heartbeat at ``heartbeat_hz`` meanwhile
        (a udpout/tcp peer only learns about us that way). Raises ``LinkError`` on a timeout.
        """
        self._require_open()
        deadline = time.monotonic() + timeout_s
        hz = self.config.heartbeat_hz
        next_send = time.monotonic()
        with self._waiting({'HEARTBEAT'}, _is_autopilot_heartbeat) as waiter:
            while True:
                until = deadline
                if hz > 0 and not self._rx_running():
                    if time.monotonic() >= next_send:
                        self._send_heartbeat()
                        next_send = time.monotonic() + 1.0 / hz
                    until = min(deadline, next_send)
                msg = self._next(waiter, until)
                if msg is not None:
                    return _heartbeat_of(msg)
                if time.monotonic() >= deadline:
                    text = f'no heartbeat from {self.config.url} within {timeout_s:g} s'
                    raise LinkError(text)

    def _ack_for_us(self, command):
        source = (self.config.source_system, self.config.source_component)

        def accept(msg):
            if msg.get_type() == 'STATUSTEXT':
                return True
            # MAVLink 2 acks name the commander; 0 = an autopilot that does not fill them in
            return msg.command == command and msg.target_system in (0, source[0]) and \
                msg.target_component in (0, source[1])
        return accept

    def command_long(self, command, params=(0.0,) * 7, timeout_s=1.0, retries=2):
        """Send COMMAND_LONG and wait for its COMMAND_ACK -> ``CommandResult`` (never raises on
        a timeout).

        params: up to 7 floats (missing ones are 0). Each of the ``1 + retries`` attempts waits
        ``timeout_s`` [s]; a resend increments ``confirmation``. An IN_PROGRESS ack stops the
        resending and restarts the wait; if no final ack follows, the result is IN_PROGRESS.
        A refusal waits ``REASON_GRACE_S`` more for the reasons. One call per command id at a
        time: concurrent calls with the same id share the acks.
        """
        params = tuple(float(p) for p in params)
        if len(params) > 7:
            msg = f'command_long: at most 7 params, got {len(params)}'
            raise ConfigError(msg)
        params += (0.0,) * (7 - len(params))
        system, component = self._require_target()
        reasons, ack, in_progress = [], None, False
        with self._waiting({'COMMAND_ACK', 'STATUSTEXT'}, self._ack_for_us(command)) as waiter:
            for attempt in range(retries + 1):
                self.send(self.mav.command_long_encode(system, component, command,
                                                       min(attempt, 255), *params))
                ack, in_progress = self._wait_ack(waiter, timeout_s, reasons)
                if ack is not None or in_progress:
                    break
            if ack is not None and ack.result != dialect.MAV_RESULT_ACCEPTED:
                self._collect_reasons(waiter, time.monotonic() + REASON_GRACE_S, reasons)
        text = '; '.join(reasons)
        if ack is not None:
            return _command_result(command, ack.result, text)
        if in_progress:
            note = f'no final COMMAND_ACK within {timeout_s:g} s of the last IN_PROGRESS'
            return _command_result(command, dialect.MAV_RESULT_IN_PROGRESS, text or note)
        note = f'no COMMAND_ACK within {timeout_s * (retries + 1):g} s'
        return _command_result(command, None, f'{note} (STATUSTEXT: {text})' if text else note)

    def _wait_ack(self, waiter, timeout_s, reasons):
        """``(final ack or None, whether an IN_PROGRESS came)``; appends STATUSTEXT reasons."""
        in_progress = False
        deadline = time.monotonic() + timeout_s
        while (msg := self._next(waiter, deadline)) is not None:
            if msg.get_type() == 'STATUSTEXT':
                _add_reason(msg, reasons)
            elif msg.result == dialect.MAV_RESULT_IN_PROGRESS:
                in_progress, deadline = True, time.monotonic() + timeout_s
            else:
                return msg, in_progress
        return None, in_progress

    def _collect_reasons(self, waiter, deadline, reasons):
        while (msg := self._next(waiter, deadline)) is not None:
            if msg.get_type() == 'STATUSTEXT':
                _add_reason(msg, reasons)

    def set_message_interval(self, msg_id, rate_hz, timeout_s=1.0):
        """Ask for message ``msg_id`` at ``rate_hz`` [Hz] (0 = stop it) -> ``CommandResult``."""
        if not isinstance(rate_hz, (int, float)) or not math.isfinite(rate_hz) or rate_hz < 0:
            msg = f'set_message_interval: rate_hz must be >= 0 (0 stops it), got {rate_hz!r}'
            raise ConfigError(msg)
        interval_us = -1.0 if rate_hz == 0 else float(round(1e6 / rate_hz))
        return self.command_long(dialect.MAV_CMD_SET_MESSAGE_INTERVAL,
                                 (float(msg_id), interval_us), timeout_s=timeout_s)

    # --- parameters ----------------------------------------------------------------------

    def param_read(self, name, timeout_s=1.0, retries=3):
        """The value of parameter ``name`` (PARAM_REQUEST_READ), or None without an answer.

        Each of the ``1 + retries`` attempts waits ``timeout_s`` [s] for the PARAM_VALUE of
        that name.
        """
        wire_name = _param_name(name)
        system, component = self._require_target()
        request = self.mav.param_request_read_encode(system, component, wire_name, -1)
        return self._param_exchange(name, request, timeout_s, retries)

    def param_set(self, name, value, timeout_s=1.0, retries=3, param_type=None):
        """Set parameter ``name`` (PARAM_SET) -> the value the autopilot echoes, or None.

        param_type: a MAV_PARAM_TYPE (default REAL32). ArduPilot converts the float to the
        parameter's own type whatever is sent, and its echo carries that type (INT8, INT32 ...
        for integer parameters in 4.7). To PX4 (the target's heartbeat says so) integer types
        are sent and read bytewise, the integer's bytes in the float field, as PX4 expects.
        """
        wire_name = _param_name(name)
        ptype = dialect.MAV_PARAM_TYPE_REAL32 if param_type is None else param_type
        system, component = self._require_target()
        wire_value = self._param_to_wire(float(value), ptype)
        request = self.mav.param_set_encode(system, component, wire_name, wire_value, ptype)
        return self._param_exchange(name, request, timeout_s, retries)

    def _param_exchange(self, name, request, timeout_s, retries):
        with self._waiting({'PARAM_VALUE'}, lambda m: m.param_id == name) as waiter:
            for _ in range(retries + 1):
                self.send(request)
                msg = self._next(waiter, time.monotonic() + timeout_s)
                if msg is not None:
                    return self._param_from_wire(msg.param_value, msg.param_type)
        return None

    def _bytewise(self):
        last = self.last_heartbeat
        return last is not None and last[1].autopilot == 'px4'

    def _param_to_wire(self, value, ptype):
        if ptype not in _INT_PARAM_FORMATS and ptype != dialect.MAV_PARAM_TYPE_REAL32:
            msg = f'param_type: expected a MAV_PARAM_TYPE of at most 32 bits, got {ptype!r}'
            raise ConfigError(msg)
        fmt = _INT_PARAM_FORMATS.get(ptype)
        if fmt is None or not self._bytewise():
            return value
        try:
            raw = struct.pack(fmt, int(value)).ljust(4, b'\0')
        except (struct.error, ValueError, OverflowError):
            msg = f'param_set: {value!r} does not fit {dialect.enums["MAV_PARAM_TYPE"][ptype].name}'
            raise ConfigError(msg) from None
        return struct.unpack('<f', raw)[0]

    def _param_from_wire(self, value, ptype):
        fmt = _INT_PARAM_FORMATS.get(ptype)
        if fmt is None or not self._bytewise():
            return float(value)
        raw = struct.pack('<f', value)[:struct.calcsize(fmt)]
        return float(struct.unpack(fmt, raw)[0])


def _param_name(name):
    if not isinstance(name, str) or not 1 <= len(name) <= 16 or not name.isascii():
        msg = f'parameter name: expected 1..16 ASCII characters, got {name!r}'
        raise ConfigError(msg)
    return name.encode('ascii')


def _add_reason(msg, reasons):
    # informational texts (boot progress, EKF status) are not reasons for a refusal
    if msg.severity <= dialect.MAV_SEVERITY_WARNING:
        reasons.append(_text_of(msg))


def _bad_reason(msg):
    if msg.get_msgId() == dialect.MAVLINK_MSG_ID_BAD_DATA:
        return msg.reason
    return f'unknown message id ({msg.get_type()})'


def _probe_udp_bind(host, port):
    """Bind (host, port) without SO_REUSEADDR and let go: pymavlink binds with it, which on
    Linux silently shares a port another SO_REUSEADDR socket (another link) already holds."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, port))
    finally:
        probe.close()
