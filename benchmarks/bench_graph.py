#!/usr/bin/env python3
"""Timing of the four-node graph: loop rates and latency in real time, real-time factor in lockstep.

Not a test: prints a table. Runs the real nodes as separate processes (the launcher's commands)
with an in-process rclpy probe on raw subscriptions (the stamps are read from the CDR bytes).

Real time (``lockstep: false``, every node on the wall clock):
  - attitude loop rate = arrival rate of ``wrench_cmd`` (target 500 Hz, within 1 %?);
  - position loop rate = arrival rate of ``attitude_setpoint`` (target 100 Hz, within 1 %?);
  - odometry-to-wrench latency = arrival time of the first ``wrench_cmd`` carrying an odometry
    stamp minus that stamp (the attitude node stamps its output with the odom it used), p50/p99
    (target p99 <= 2 ms); also the rates the nodes report in ``diagnostics``.
Lockstep (``lockstep: true``, 1 kHz physics, the ``helix`` scenario): real-time factor = sim
  time / wall time of ``/clock`` with only a ``/clock`` probe, with the loops at the nodes'
  defaults (attitude 500 Hz, position and reference 100 Hz; target >= 3x) and at the scenario's
  rates (500/500 Hz: the position loop on every step's path); and of a full
  ``quad-fntsmc launch --lockstep`` (scenario rates; its monitor also captures every stream;
  target >= 2.5x), and the same with ``--compose``, the nodes in the launcher's process (target
  >= 6x; issue 11).
``--compose`` in real time (params file rates): the attitude loop's rate (500 Hz +-1 %) and the
  odometry-to-wrench latency p99 (<= 0.5 ms), publish to publish, as the launcher's in-process
  monitor times them.

Usage: ``python benchmarks/bench_graph.py [--rt-seconds 10] [--lockstep-seconds 20]``.
The ROS domain defaults to one derived from the pid with LOCALHOST discovery (set
``ROS_DOMAIN_ID`` to choose).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quad_fntsmc import launcher, recording  # noqa: E402

ATTITUDE_HZ = 500.0
POSITION_HZ = 100.0
LATENCY_P99_TARGET_MS = 2.0
RTF_TARGET = 3.0
LAUNCH_RTF_TARGET = 2.5
"""``quad-fntsmc launch --lockstep`` at the scenario's rates, separate processes (issue 11)."""
COMPOSED_RTF_TARGET = 6.0
"""The same with ``--compose`` (issue 11)."""
COMPOSED_P99_TARGET_MS = 0.5
"""``--compose`` in real time: odometry-to-wrench p99, publish to publish (issue 11)."""


def _isolate_domain():
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def _next_domain():
    """A ROS domain of its own for the next graph: measured by a second probe context of this
    process in the domain of the first, a lockstep graph ran ~15 % slower (docs/interfaces.md,
    Known limits), which would make the figures depend on the phase order."""
    os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['ROS_DOMAIN_ID']) % 101 + 1)


class Probe:
    """Raw subscriptions recording (arrival ns, stamp ns) per topic; diagnostics decoded."""

    def __init__(self, topics, namespace='/', diagnostics=False):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('bench_probe', namespace=namespace, context=self.context,
                                      enable_rosout=False)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.samples = {topic: [] for topic in topics}
        for topic, msgtype in topics.items():
            self.node.create_subscription(
                recording.message_class(msgtype), topic,
                lambda data, k=topic: self.samples[k].append(
                    (time.time_ns(), recording.cdr_stamp_ns(data))), qos, raw=True)
        self.diag = {}
        if diagnostics:
            from diagnostic_msgs.msg import DiagnosticArray
            self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diag, 10)
        from quad_fntsmc.nodes.common import make_executor
        self.executor = make_executor(self.context)   # the nodes' (not rclpy's EventsExecutor)
        self.executor.add_node(self.node)

    def _on_diag(self, msg):
        for status in msg.status:
            self.diag[status.name] = {kv.key: kv.value for kv in status.values}

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def clear(self):
        for v in self.samples.values():
            v.clear()

    def close(self):
        import rclpy
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _start_graph(cfg, position_rate_hz=None):
    launcher.warm_numba_cache(cfg)
    scratch = tempfile.mkdtemp(prefix='bench_graph_')
    overrides = launcher.write_overrides(cfg, scratch)
    children = [launcher.Child(name, launcher.node_command(cfg, name, module,
                                                           overrides_file=overrides))
                for name, module in launcher.NODES]
    if position_rate_hz:
        extra = Path(scratch) / 'position_rate.yaml'
        extra.write_text(''.join(f'/**/{name}:\n  ros__parameters:\n'
                                 f'    rate_hz: {float(position_rate_hz)}\n'
                                 for name in ('position_controller', 'trajectory')))
        for child in children:
            if child.name in ('position_controller', 'trajectory'):
                child.argv = [*child.argv, '--params-file', str(extra)]
    group = launcher.ProcessGroup(children, env=launcher.child_env(), echo=False)
    group.start()
    return group


def _wait_running(probe, topic, group, timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        probe.spin_for(0.1)
        dead = group.first_exited()
        if dead is not None:
            tail = '\n'.join(dead.tail)
            msg = f'{dead.name} exited ({launcher.describe_exit(dead.returncode)}):\n{tail}'
            raise RuntimeError(msg)
        if len(probe.samples[topic]) > 50:
            return
    msg = f'no {topic} within {timeout:g} s'
    raise RuntimeError(msg)


def _rate(samples):
    arr = np.array([s[0] for s in samples], dtype=np.int64)
    if arr.size < 2:
        return float('nan'), float('nan')
    gaps = np.diff(arr) * 1e-9
    return (arr.size - 1) / ((arr[-1] - arr[0]) * 1e-9), float(np.percentile(gaps, 99) * 1e3)


def odom_to_wrench_latency(odom, wrench):
    """Latencies [ms] from each odometry stamp to the arrival of the wrench that answers it.

    ``odom``, ``wrench``: lists of (arrival ns, stamp ns). When the wrenches carry the stamp of
    the odometry they were computed from (docs/interfaces.md), the answer is the first wrench
    with that stamp (``method='stamp'``). Otherwise (a timer-stamped wrench) it is the first
    wrench stamped at or after the odometry stamp (``method='next'``, includes the timer phase).
    """
    o_st = np.unique(np.array([s for _a, s in odom], dtype=np.int64))
    w = np.array(wrench, dtype=np.int64).reshape(-1, 2)
    if o_st.size == 0 or w.shape[0] == 0:
        return np.zeros(0), 'none'
    w_arr, w_st = w[:, 0], w[:, 1]
    idx = np.clip(np.searchsorted(o_st, w_st), 1, o_st.size - 1)
    nearest = np.minimum(np.abs(o_st[idx] - w_st), np.abs(o_st[idx - 1] - w_st))
    exact = nearest < 2_000  # float-seconds stamps lose a few hundred ns
    if exact.mean() > 0.5:
        first = {}
        for arrival, stamp, ok in zip(w_arr, w_st, exact):
            if ok:
                key = o_st[np.argmin(np.abs(o_st - stamp))]
                first.setdefault(int(key), int(arrival))
        return np.array([(a - s) * 1e-6 for s, a in first.items()]), 'stamp'
    order = np.argsort(w_st, kind='stable')
    w_arr, w_st = w_arr[order], w_st[order]
    j = np.searchsorted(w_st, o_st)
    ok = j < w_st.size
    return (w_arr[j[ok]] - o_st[ok]) * 1e-6, 'next'


def bench_real_time(args):
    """Real-time graph: achieved loop rates and odom-to-wrench latency."""
    cfg = _config(args, lockstep=False, scenario=args.rt_scenario)
    topics = {'odom': 'nav_msgs/msg/Odometry', 'wrench_cmd': 'geometry_msgs/msg/WrenchStamped',
              'attitude_setpoint': 'trajectory_msgs/msg/MultiDOFJointTrajectory'}
    probe = Probe(topics, diagnostics=True)
    group = _start_graph(cfg)
    try:
        _wait_running(probe, 'wrench_cmd', group)
        probe.spin_for(args.settle_seconds)
        probe.clear()
        probe.spin_for(args.rt_seconds)
        if group.first_exited() is not None:
            dead = group.first_exited()
            msg = f'{dead.name} died during the real-time run:\n' + '\n'.join(dead.tail)
            raise RuntimeError(msg)
    finally:
        group.stop()
        probe.close()
    att_rate, att_gap99 = _rate(probe.samples['wrench_cmd'])
    pos_rate, pos_gap99 = _rate(probe.samples['attitude_setpoint'])
    odom_rate, _ = _rate(probe.samples['odom'])
    lat, method = odom_to_wrench_latency(probe.samples['odom'], probe.samples['wrench_cmd'])
    diag_rates = {name.strip('/'): values.get('loop_rate_hz')
                  for name, values in probe.diag.items()}
    return {
        'attitude_rate_hz': att_rate, 'attitude_gap_p99_ms': att_gap99,
        'position_rate_hz': pos_rate, 'position_gap_p99_ms': pos_gap99,
        'odom_rate_hz': odom_rate,
        'latency_p50_ms': float(np.percentile(lat, 50)) if lat.size else float('nan'),
        'latency_p99_ms': float(np.percentile(lat, 99)) if lat.size else float('nan'),
        'latency_max_ms': float(lat.max()) if lat.size else float('nan'),
        'latency_method': method, 'latency_samples': int(lat.size),
        'diagnostics_loop_rate_hz': diag_rates,
    }


def bench_lockstep_clock_only(args, position_rate_hz=None):
    """Lockstep graph with a /clock-only probe: sim time per wall time (position loop and
    reference at ``position_rate_hz``; None: the scenario's)."""
    cfg = _config(args, lockstep=True, scenario=args.scenario)
    probe = Probe({'/clock': 'rosgraph_msgs/msg/Clock'})
    group = _start_graph(cfg, position_rate_hz=position_rate_hz)
    try:
        _wait_running(probe, '/clock', group)
        probe.clear()
        probe.spin_for(args.lockstep_seconds)
    finally:
        group.stop()
        probe.close()
    s = probe.samples['/clock']
    wall = (s[-1][0] - s[0][0]) * 1e-9
    sim = (s[-1][1] - s[0][1]) * 1e-9
    return {'rtf': sim / wall if wall > 0 else float('nan'), 'sim_s': sim, 'wall_s': wall}


def _launch_json(argv):
    """The JSON result of ``quad-fntsmc launch --json --quiet ARGV`` (RuntimeError with its
    stderr when it fails)."""
    cmd = [sys.executable, '-m', 'quad_fntsmc.launcher', '--json', '--quiet', *argv]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          env=launcher.child_env())
    if proc.returncode != 0:
        msg = f'launch {" ".join(argv)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}'
        raise RuntimeError(msg)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_lockstep_launch(args, compose=False):
    """A full ``quad-fntsmc launch --lockstep --json`` (monitor captures every stream);
    ``compose``: with ``--compose`` (the nodes in the launcher's process)."""
    return _launch_json(['--scenario', args.scenario, '--controller', args.controller,
                         '--lockstep', '--duration', str(args.lockstep_sim_seconds),
                         *(['--compose'] if compose else [])])


def bench_composed_real_time(args):
    """``quad-fntsmc launch --compose --json`` in real time at the params file's rates (500/100
    Hz): the attitude loop's rate and odometry-to-wrench latency as its in-process monitor
    times them (publish to publish, ``command_timing`` of the result), and under ``gc`` the
    process's full garbage collections during the flight (``heap.FrozenHeap``)."""
    result = _launch_json(['--compose', '--controller', args.controller, '--duration',
                           str(args.rt_seconds + args.settle_seconds)])
    return dict(result['command_timing'], gc=result['gc'])


def _config(args, lockstep, scenario):
    argv = ['--controller', args.controller, '--duration', '1e6']
    argv += ['--params', args.params] if args.params else []
    argv += ['--scenario', scenario] if scenario else []
    argv += ['--lockstep'] if lockstep else []
    return launcher.resolve_config(launcher.build_parser().parse_args(argv))


def _row(name, value, target, ok):
    verdict = '' if ok is None else ('yes' if ok else 'NO')
    print(f'| {name:38s} | {value:>14s} | {target:>12s} | {verdict:>4s} |')


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--scenario', default='helix', help='lockstep runs (1 kHz physics)')
    p.add_argument('--rt-scenario', default=None,
                   help='real-time run (default: none, the params file: 500/100 Hz loops)')
    p.add_argument('--controller', default='fntsmc_rbfnn')
    p.add_argument('--params', default=None)
    p.add_argument('--rt-seconds', type=float, default=10.0, help='real-time measuring window')
    p.add_argument('--settle-seconds', type=float, default=2.0)
    p.add_argument('--lockstep-seconds', type=float, default=15.0,
                   help='wall time of the /clock-only lockstep run')
    p.add_argument('--lockstep-sim-seconds', type=float, default=30.0,
                   help='sim time of the full launch run')
    p.add_argument('--position-rate-hz', type=float, default=POSITION_HZ,
                   help='position loop (and reference) rate of the lockstep /clock-probe run '
                        'held to the target (default: the nodes\' default, 100 Hz)')
    p.add_argument('--skip', action='append', default=[],
                   choices=['rt', 'clock', 'clock-scenario', 'launch', 'compose',
                            'rt-compose'])
    p.add_argument('--json', action='store_true')
    args = p.parse_args(argv)
    _isolate_domain()
    results = {'cpus': os.cpu_count(), 'domain': os.environ['ROS_DOMAIN_ID']}
    if 'rt' not in args.skip:
        results['real_time'] = bench_real_time(args)
    if 'clock' not in args.skip:
        _next_domain()
        results['lockstep_clock_probe'] = bench_lockstep_clock_only(args, args.position_rate_hz)
    if 'clock-scenario' not in args.skip:
        _next_domain()
        results['lockstep_clock_probe_scenario_rates'] = bench_lockstep_clock_only(args)
    if 'launch' not in args.skip:
        _next_domain()
        results['lockstep_launch'] = bench_lockstep_launch(args)
    if 'compose' not in args.skip:
        _next_domain()
        results['lockstep_launch_composed'] = bench_lockstep_launch(args, compose=True)
    if 'rt-compose' not in args.skip:
        _next_domain()
        results['real_time_composed'] = bench_composed_real_time(args)
    if args.json:
        print(json.dumps(results, default=str))
        return 0
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'\nnode graph timing (real time: {args.rt_scenario or "params file"}, lockstep: '
          f'{args.scenario}; {args.controller}; {os.cpu_count()} CPUs, load {load:.1f})')
    print(f'| {"figure":38s} | {"value":>14s} | {"target":>12s} | {"met":>4s} |')
    print(f'|{"-" * 40}|{"-" * 16}|{"-" * 14}|{"-" * 6}|')
    rt = results.get('real_time')
    if rt:
        for key, target, label in (('attitude_rate_hz', ATTITUDE_HZ, 'attitude loop rate [Hz]'),
                                   ('position_rate_hz', POSITION_HZ, 'position loop rate [Hz]')):
            v = rt[key]
            _row(label, f'{v:.2f}', f'{target:g} +-1%', abs(v - target) <= 0.01 * target)
        _row('attitude loop gap p99 [ms]', f'{rt["attitude_gap_p99_ms"]:.2f}', '', None)
        _row('position loop gap p99 [ms]', f'{rt["position_gap_p99_ms"]:.2f}', '', None)
        _row('plant odom rate [Hz]', f'{rt["odom_rate_hz"]:.2f}', '500', None)
        _row('odom -> wrench latency p50 [ms]', f'{rt["latency_p50_ms"]:.3f}', '', None)
        _row('odom -> wrench latency p99 [ms]', f'{rt["latency_p99_ms"]:.3f}',
             f'<= {LATENCY_P99_TARGET_MS:g}', rt['latency_p99_ms'] <= LATENCY_P99_TARGET_MS)
        _row('odom -> wrench latency max [ms]', f'{rt["latency_max_ms"]:.3f}', '', None)
        _row('latency method (stamp|next), samples', f'{rt["latency_method"]} '
             f'{rt["latency_samples"]}', '', None)
        for name, rate in sorted(rt['diagnostics_loop_rate_hz'].items()):
            _row(f'diagnostics loop_rate_hz {name}'[:38], str(rate), '', None)
    from quad_fntsmc.core.scenarios import get_scenario
    sc = get_scenario(args.scenario)
    ck = results.get('lockstep_clock_probe')
    if ck:
        _row(f'lockstep RTF, loops {ATTITUDE_HZ:g}/{args.position_rate_hz:g} Hz',
             f'{ck["rtf"]:.2f}x', f'>= {RTF_TARGET:g}x', ck['rtf'] >= RTF_TARGET)
    ck = results.get('lockstep_clock_probe_scenario_rates')
    if ck:
        _row(f'lockstep RTF, loops {sc.control_rate_hz:g}/{sc.position_rate_hz:g} Hz '
             f'({args.scenario})', f'{ck["rtf"]:.2f}x', '', None)
    ln = results.get('lockstep_launch')
    if ln:
        _row('lockstep RTF, quad-fntsmc launch', f'{ln["real_time_factor"]:.2f}x',
             f'>= {LAUNCH_RTF_TARGET:g}x', ln['real_time_factor'] >= LAUNCH_RTF_TARGET)
        _row('  launch rmse_position_m', f'{ln["rmse_position_m"]:.6f}', '', None)
    ct = results.get('real_time_composed')
    if ct:
        _row('--compose real time: attitude loop [Hz]', f'{ct["rate_hz"]:.2f}',
             f'{ATTITUDE_HZ:g} +-1%', abs(ct['rate_hz'] - ATTITUDE_HZ) <= 0.01 * ATTITUDE_HZ)
        _row('--compose odom -> wrench p50 [ms]', f'{ct["p50_ms"]:.3f}', '', None)
        _row('--compose odom -> wrench p99 [ms]', f'{ct["p99_ms"]:.3f}',
             f'<= {COMPOSED_P99_TARGET_MS:g}', ct['p99_ms'] <= COMPOSED_P99_TARGET_MS)
        _row('--compose odom -> wrench max [ms]', f'{ct["max_ms"]:.3f}', '', None)
        _row('--compose full gc in flight, max [ms]',
             f'{ct["gc"]["full_collections"]}, {ct["gc"]["max_pause_ms"]:.1f}', '', None)
    ln = results.get('lockstep_launch_composed')
    if ln:
        _row('lockstep RTF, launch --compose', f'{ln["real_time_factor"]:.2f}x',
             f'>= {COMPOSED_RTF_TARGET:g}x', ln['real_time_factor'] >= COMPOSED_RTF_TARGET)
        _row('  --compose rmse_position_m', f'{ln["rmse_position_m"]:.6f}', '', None)
    return 0


if __name__ == '__main__':
    sys.exit(main())
