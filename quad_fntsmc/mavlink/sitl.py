"""ArduPilot's ArduCopter SITL as a child process, on loopback, for ``--sitl ardupilot`` and the
tests: the user's own build, found through ``ARDUPILOT_SITL`` (``build/sitl/bin/arducopter``) and
``ARDUPILOT_DEFAULTS`` (``Tools/autotest/default_params/copter.parm``).

The EKF needs about 42 s of autopilot time after boot before it will arm. :class:`ArduPilotSitl`
boots at ``boot_speedup`` (10: about 4 s), watches a side MAVLink port of its own (SERIAL1) until
the estimator is ready, then sets ``SIM_SPEEDUP`` to 1 there and closes it: the flight itself runs
at speed 1, which figures need (SITL sleeps in wall-clock chunks; faster runs add tens of ms of
jitter to every message). The main MAVLink port (SERIAL0) sends to ``127.0.0.1:port``, where the
bridge listens (``udpin:127.0.0.1:port``). Other serial ports are off, so nothing listens on TCP;
SITL's RC-input UDP port (5501 + 10 I) still binds on every interface (SITL has no switch for
it): run inside a private network namespace for full isolation (docs/mavlink.md).
"""

import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from quad_fntsmc.errors import ConfigError, LinkError
from quad_fntsmc.mavlink.link import Link, LinkConfig

ENV_BINARY = 'ARDUPILOT_SITL'
ENV_DEFAULTS = 'ARDUPILOT_DEFAULTS'
EKF_READY_FLAGS = 16 | 512          # EKF_POS_HORIZ_ABS | EKF_PRED_POS_HORIZ_ABS
EKF_UNINITIALIZED = 1024
PREARM_CHECK = 0x10000000           # MAV_SYS_STATUS_PREARM_CHECK
SIDE_SYSTEM = 254
"""Our system id on the side port (the bridge uses its own)."""


def find_sitl(binary=None, defaults=None):
    """(binary, defaults file) from the arguments or ``ARDUPILOT_SITL`` / ``ARDUPILOT_DEFAULTS``;
    ConfigError saying what to set when either is missing."""
    binary = binary or os.environ.get(ENV_BINARY, '')
    defaults = defaults or os.environ.get(ENV_DEFAULTS, '')
    if not binary or not os.access(binary, os.X_OK):
        msg = (f'{ENV_BINARY} must name the ArduCopter SITL binary of an ArduPilot build '
               f'(build/sitl/bin/arducopter), got {binary!r}')
        raise ConfigError(msg)
    if not defaults or not Path(defaults).is_file():
        msg = (f'{ENV_DEFAULTS} must name its defaults file '
               f'(Tools/autotest/default_params/copter.parm), got {defaults!r}')
        raise ConfigError(msg)
    return str(binary), str(defaults)


class ArduPilotSitl:
    """One ArduCopter SITL instance (see the module docstring); a context manager.

    Args:
        port: UDP port the main MAVLink link sends to (the bridge's ``udpin`` port).
        params: extra defaults {NAME: value} (e.g. GUID_OPTIONS, SIM_WIND_SPD), written to a
            file after ``ARDUPILOT_DEFAULTS`` (SITL ignores unknown names silently: check
            important ones with PARAM_REQUEST_READ).
        instance: SITL instance (-I), which shifts its own ports by 10 per instance.
        boot_speedup: speed until the estimator is ready; 1 keeps the real 42 s.
    """

    def __init__(self, port=14550, params=None, instance=0, boot_speedup=10.0, binary=None,
                 defaults=None, home=None):
        self.binary, self.defaults = find_sitl(binary, defaults)
        self.port, self.instance, self.boot_speedup = int(port), int(instance), float(boot_speedup)
        self.side_port = self.port + 1
        self.params = dict(params or {})
        self.home = home
        self.process = None
        self.workdir = None
        self.ready_after_s = None

    @property
    def url(self):
        """The URL the bridge connects with."""
        return f'udpin:127.0.0.1:{self.port}'

    def command(self):
        """The argv that starts SITL (run in its working directory)."""
        files = [self.defaults]
        if self.params:
            extra = Path(self.workdir) / 'extra.parm'
            extra.write_text(''.join(f'{k} {v}\n' for k, v in self.params.items()))
            files.append(str(extra))
        argv = [self.binary, '--model', 'quad', '--speedup', f'{self.boot_speedup:g}',
                f'-I{self.instance}', '-w', '--defaults', ','.join(files),
                '--serial0', f'udpclient:127.0.0.1:{self.port}',
                '--serial1', f'udpclient:127.0.0.1:{self.side_port}',
                '--serial2', 'none', '--serial5', 'none', '--serial6', 'none',
                '--serial7', 'none', '--serial8', 'none']
        if self.home:
            argv += ['--home', self.home]
        return argv

    def start(self, ready_timeout_s=90.0):
        """Start SITL, wait for its estimator, slow it to speed 1 (LinkError on failure; the
        process is stopped then)."""
        self.workdir = tempfile.mkdtemp(prefix='quad_fntsmc_sitl_')
        side = Link(LinkConfig(url=f'udpin:127.0.0.1:{self.side_port}',
                               source_system=SIDE_SYSTEM, heartbeat_hz=0.0),
                    log=lambda text: None)      # SITL's boot chatter on the port is not MAVLink
        try:
            side.open(timeout_s=5.0)
            t0 = time.monotonic()
            self.process = subprocess.Popen(self.command(), cwd=self.workdir,
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                            start_new_session=True)
            side.wait_heartbeat(timeout_s=20.0)
            self._wait_ready(side, ready_timeout_s)
            if self.boot_speedup != 1.0:
                echoed = side.param_set('SIM_SPEEDUP', 1.0)
                if echoed is None or abs(echoed - 1.0) > 1e-6:
                    msg = f'SITL did not take SIM_SPEEDUP 1 (answered {echoed})'
                    raise LinkError(msg)
            self.ready_after_s = time.monotonic() - t0
        except BaseException:
            side.close()
            self.stop()
            raise
        side.close()
        return self

    @staticmethod
    def _wait_ready(side, timeout_s):
        state = {'ekf': False, 'prearm': False, 'gps': False}
        done = threading.Event()

        def on_message(msg):
            kind = msg.get_type()
            if kind == 'EKF_STATUS_REPORT':
                state['ekf'] = (msg.flags & EKF_READY_FLAGS) == EKF_READY_FLAGS and \
                    not msg.flags & EKF_UNINITIALIZED
            elif kind == 'SYS_STATUS':
                state['prearm'] = bool(msg.onboard_control_sensors_health & PREARM_CHECK)
            elif kind == 'GPS_RAW_INT':
                state['gps'] = msg.fix_type >= 3
            if all(state.values()):
                done.set()
        side.start(on_message)
        for msg_id in (193, 1, 24):      # EKF_STATUS_REPORT, SYS_STATUS, GPS_RAW_INT
            side.set_message_interval(msg_id, 5.0)
        if not done.wait(timeout_s):
            msg = f'SITL estimator not ready within {timeout_s:g} s of wall time ({state})'
            raise LinkError(msg)

    def kill(self):
        """SIGKILL the autopilot (a vehicle that dies mid-flight)."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def stop(self):
        """SIGTERM (exit 0), SIGKILL after 5 s; remove the working directory."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None

    def __enter__(self):
        return self.start() if self.process is None else self

    def __exit__(self, *exc):
        self.stop()
        return False
