"""Tracking on ArduPilot's ArduCopter SITL: the node graph through the MAVLink bridge against
ArduPilot's own GUIDED position controller, on the same circle in one SITL run.

    ARDUPILOT_SITL=.../arducopter ARDUPILOT_DEFAULTS=.../copter.parm \
        python benchmarks/bench_sitl_circle.py [--wind 3] [--level attitude|rates]

The circle is the ``circle_fast`` scenario: R 1.5 m at 2 m/s, 5 m up, the speed ramped in over
2 s, two laps, scored on LOCAL_POSITION_NED (the autopilot's estimate) against the analytic
reference, skipping the first half lap. SITL at speed 1 (after its estimator is ready).

1. **Ours**: ``quad-fntsmc launch --backend mavlink --scenario circle_fast`` (take-off by
   ArduPilot, then the trajectory and the FNTSMC + RBFNN position loop over SET_ATTITUDE_TARGET
   with the body-rate feed-forward and the prediction over the loop's latency, then landing),
   its figures from the launcher's JSON. Meanwhile a side MAVLink port of the SITL records
   ATTITUDE_TARGET, the attitude target after ArduPilot's input shaping; its lag behind our
   commanded attitude (as the run's bag received it) is the cross-correlation peak of roll and
   pitch.
2. **ArduPilot's own**: on the side port, GUIDED, arm, take off, and the same circle as
   SET_POSITION_TARGET_LOCAL_NED (position + velocity + acceleration) at 50 Hz. Its kinematic
   limits are raised for the run (:data:`ARDUPILOT_LIMITS`): at the defaults its shaped target
   cannot turn on this circle and the vehicle spirals out by 3-4 m.

Measured (2 CPUs, the SITL sharing them; six runs, docs/mavlink.md): ours 1.41-1.54 cm,
ArduPilot's own 8.5-10.7 cm, the attitude-target lag -10 to +28 ms (about none: the
feed-forward takes ArduPilot's input shaping out of the loop; without it the issue's client
measured ~145 ms). ``--wind 3``: ours 1.54 cm, ArduPilot's own 14.2 cm (one run).
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quad_fntsmc.core.mathutil import quat_to_euler  # noqa: E402
from quad_fntsmc.core.scenarios import get_scenario  # noqa: E402
from quad_fntsmc.core.trajectory import make_trajectory  # noqa: E402
from quad_fntsmc.mavlink import frames  # noqa: E402
from quad_fntsmc.mavlink.bridge import (CMD_ARM_DISARM, CMD_DO_SET_MODE,  # noqa: E402
                                        CMD_NAV_TAKEOFF, MSG, BootClock)
from quad_fntsmc.mavlink.flavours import ARDUPILOT  # noqa: E402
from quad_fntsmc.mavlink.link import Link, LinkConfig  # noqa: E402
from quad_fntsmc.mavlink.sitl import ArduPilotSitl  # noqa: E402

SCENARIO = 'circle_fast'
PORT = 14750
ATTITUDE_TARGET, LOCAL_POSITION_NED = 83, MSG['LOCAL_POSITION_NED']
POSITION_TARGET_MASK = 0b0000_1100_0000_0000      # use position, velocity, acceleration; no yaw
# ArduPilot's GUIDED shapes a position target with its kinematic limits, WPNAV_ACCEL (default
# 250 cm/s^2) and PSC_JERK_XY (5 m/s^3). The circle needs 267 cm/s^2 of centripetal acceleration
# and 3.6 m/s^3 of jerk: at the defaults the shaped target cannot turn and the vehicle spirals out
# (3-4 m off). Raised so that its controller is judged on tracking, not on its limits. They do
# not touch SET_ATTITUDE_TARGET (our leg).
ARDUPILOT_LIMITS = {'WPNAV_ACCEL': 500, 'PSC_JERK_XY': 20}


def _roll_pitch(q_xyzw):
    e = np.zeros(3)
    quat_to_euler(np.asarray(q_xyzw, dtype=float), e)
    return e[:2]


class SideLog:
    """The SITL's side port: ATTITUDE_TARGET and LOCAL_POSITION_NED, on the local clock."""

    def __init__(self, sitl):
        self.link = Link(LinkConfig(url=f'udpin:127.0.0.1:{sitl.side_port}', source_system=250),
                         log=lambda text: None)
        self.clock = BootClock()
        self.target, self.position = [], []
        self.lock = threading.Lock()

    def start(self):
        self.link.open()
        self.link.wait_heartbeat(10.0)
        self.link.start(self._on_message)
        for msg_id in (ATTITUDE_TARGET, LOCAL_POSITION_NED):
            self.link.set_message_interval(msg_id, 50.0)
        return self

    def _on_message(self, msg):
        kind = msg.get_type()
        if kind not in ('ATTITUDE_TARGET', 'LOCAL_POSITION_NED'):
            return
        t = self.clock.stamp(msg.time_boot_ms, time.time_ns()) * 1e-9
        with self.lock:
            if kind == 'ATTITUDE_TARGET':
                self.target.append((t, *_roll_pitch(frames.quat_ned_frd_to_enu_flu(*msg.q))))
            else:
                p_v = frames.local_position_ned_to_enu(msg.x, msg.y, msg.z, msg.vx, msg.vy,
                                                       msg.vz)
                self.position.append((t, *p_v))


def lag_s(t_cmd, rp_cmd, t_target, rp_target, max_lag=0.3, step=0.002):
    """The delay [s] of the target behind the command: argmax over d of the correlation of
    roll/pitch command(t) with target(t + d)."""
    grid = np.arange(max(t_cmd[0], t_target[0]) + max_lag, min(t_cmd[-1], t_target[-1]) - max_lag,
                     step)
    best, best_d = -np.inf, 0.0
    for d in np.arange(-0.05, max_lag, step):
        c = sum(np.dot(np.interp(grid, t_cmd, rp_cmd[:, i]) - rp_cmd[:, i].mean(),
                       np.interp(grid + d, t_target, rp_target[:, i]) - rp_target[:, i].mean())
                for i in range(2))
        if c > best:
            best, best_d = c, d
    return best_d


def fly_ours(sitl, level, side):
    """The graph through the launcher; returns (its JSON, attitude-target lag [s])."""
    bag = Path(tempfile.mkdtemp(prefix='bench_sitl_')) / 'bag'
    env = dict(os.environ, ROS_DOMAIN_ID=str(os.getpid() % 90 + 5),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    argv = [sys.executable, '-m', 'quad_fntsmc.cli', 'launch', '--backend', 'mavlink',
            '--mavlink-url', sitl.url, '--scenario', SCENARIO, '--level', level, '--json',
            '--quiet', '--record', str(bag)]
    out = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=REPO, check=False)
    if out.returncode != 0:
        print(out.stderr[-3000:], file=sys.stderr)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    from rosbags.highlevel import AnyReader
    t_cmd, rp_cmd = [], []
    with AnyReader([Path(result['bag'])]) as reader:
        conns = [c for c in reader.connections if c.topic.endswith('/attitude_setpoint')]
        for conn, stamp, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            r = m.points[0].transforms[0].rotation
            t_cmd.append(stamp * 1e-9)
            rp_cmd.append(_roll_pitch((r.x, r.y, r.z, r.w)))
    with side.lock:
        target = np.array(side.target)
    lag = lag_s(np.array(t_cmd), np.array(rp_cmd), target[:, 0], target[:, 1:3]) \
        if len(t_cmd) > 100 and len(target) > 100 else math.nan
    return result, lag


def fly_ardupilot(side, duration, metric_start):
    """ArduPilot's own GUIDED position controller on the same circle; returns its figures."""
    link = side.link
    for cmd, params in ((CMD_DO_SET_MODE, ARDUPILOT.set_mode_params('GUIDED')),
                        (CMD_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0)),
                        (CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 5.0))):
        result = link.command_long(cmd, params, timeout_s=2.0)
        if not result.accepted:
            msg = f'ArduPilot refused command {cmd}: {result.result_name} {result.text}'
            raise RuntimeError(msg)
    end = time.monotonic() + 40.0
    while time.monotonic() < end and not (side.position and side.position[-1][3] > 4.85):
        time.sleep(0.1)
    time.sleep(2.0)
    p0 = np.array(side.position[-1][1:4])
    sc = get_scenario(SCENARIO)
    params = dict(sc.trajectory_params)
    start = make_trajectory(sc.trajectory_kind, **params).sample(0.0)[0:3]
    params['center'] = tuple(np.asarray(params['center']) + p0 - start)
    t0 = time.time()
    traj = make_trajectory(sc.trajectory_kind, **params, t0=t0)
    n0 = len(side.position)
    while time.time() < t0 + duration:
        r = traj.sample(time.time())
        pos, vel, acc = (frames.enu_to_ned(*r[i:i + 3]) for i in (0, 3, 6))
        link.send(link.mav.set_position_target_local_ned_encode(
            0, link.target[0], link.target[1], 1, POSITION_TARGET_MASK, *pos, *vel, *acc, 0, 0))
        time.sleep(0.02)
    link.command_long(CMD_DO_SET_MODE, ARDUPILOT.set_mode_params('LAND'))
    samples = np.array(side.position[n0:])
    t = samples[:, 0]
    window = (t >= t0 + metric_start) & (t <= t0 + duration)
    ref = traj.sample(t[window])[:, 0:3]
    err = np.linalg.norm(samples[window, 1:4] - ref, axis=1)
    return {'rmse_position_m': float(np.sqrt(np.mean(err ** 2))),
            'max_position_error_m': float(err.max()), 'samples': int(window.sum())}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--wind', type=float, default=0.0, help='uniform wind [m/s] from north')
    parser.add_argument('--level', default='attitude', choices=('attitude', 'rates'))
    args = parser.parse_args()
    params = dict(GUID_OPTIONS=8, **ARDUPILOT_LIMITS)
    if args.wind:
        params.update({'SIM_WIND_SPD': args.wind, 'SIM_WIND_DIR': 0, 'SIM_WIND_T': 1,
                       'SIM_WIND_TURB': 0})
    sc = get_scenario(SCENARIO)
    with ArduPilotSitl(port=PORT, params=params) as sitl:
        side = SideLog(sitl).start()
        ours, lag = fly_ours(sitl, args.level, side)
        end = time.monotonic() + 60.0
        while time.monotonic() < end and (side.position and side.position[-1][3] > 0.2):
            time.sleep(0.2)
        time.sleep(3.0)
        theirs = fly_ardupilot(side, sc.duration, sc.metric_start)
        side.link.close()
    print(f'\n{SCENARIO} on ArduCopter SITL (speed 1), wind {args.wind:g} m/s, scored on '
          'LOCAL_POSITION_NED after the first half lap\n')
    print('| controller | RMSE [cm] | max [cm] | attitude-target lag [ms] |')
    print('|---|---:|---:|---:|')
    print(f'| quad_fntsmc fntsmc_rbfnn over SET_ATTITUDE_TARGET ({args.level}) | '
          f'{100 * ours["rmse_position_m"]:.2f} | {100 * ours["max_position_error_m"]:.2f} | '
          f'{1000 * lag:.0f} |')
    print(f'| ArduPilot GUIDED position controller (SET_POSITION_TARGET_LOCAL_NED) | '
          f'{100 * theirs["rmse_position_m"]:.2f} | {100 * theirs["max_position_error_m"]:.2f} '
          '| - |')
    print(f'\nours: {ours.get("error") or "flew"}; target <= 1.5 cm at 2 m/s without wind')


if __name__ == '__main__':
    main()
