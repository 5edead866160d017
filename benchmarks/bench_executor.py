#!/usr/bin/env python3
"""Per-message cost of the node plumbing: executor x message handling (not a test).

An echo node in a child process answers a pinger here with nav_msgs/Odometry; printed per
variant: round trip p50/p99 and the CPU time the echo process spends per message (from
/proc/<pid>/stat, so it includes the DDS threads). Variants:

- ``rclpy``: rclpy's SingleThreadedExecutor, message objects (what rclpy tutorials do);
- ``lean``: :class:`quad_fntsmc.nodes.executor.LeanExecutor`, message objects;
- ``lean+cdr``: LeanExecutor, raw subscription + the bytes decoded/re-encoded by
  :mod:`quad_fntsmc.nodes.cdr` (what the nodes do).

The echo node has what a controller node has: parameter services, rosout, four more
publishers, three more (idle) subscriptions and a 2 Hz timer.
Usage: ``python benchmarks/bench_executor.py [--n 3000]``.
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
VARIANTS = ('rclpy', 'lean', 'lean+cdr')


def echo(variant):
    """Child: echo ``ping`` to ``pong`` until terminated."""
    sys.path.insert(0, str(REPO))
    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from quad_fntsmc.nodes import conversions as C
    from quad_fntsmc.nodes.executor import LeanExecutor
    rclpy.init()
    node = rclpy.create_node('bench_echo')
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Odometry, 'pong', qos)
    for name in ('estimate', 'sliding_surface', 'weight_norm', 'diagnostics'):
        node.create_publisher(Vector3Stamped, f'~/{name}', qos)
    for name in ('setpoint', 'goal', 'extra'):        # idle inputs, as in a controller node
        node.create_subscription(Vector3Stamped, f'~/{name}', lambda _m: None, qos)
    node.create_timer(0.5, lambda: None)
    if variant == 'lean+cdr':
        def on_ping(buf):
            stamp, state = C.state_from_odometry_cdr(buf)
            pub.publish(C.odometry_cdr(state, stamp))
        node.create_subscription(Odometry, 'ping', on_ping, qos, raw=True)
    else:
        node.create_subscription(Odometry, 'ping', pub.publish, qos)
    executor = SingleThreadedExecutor() if variant == 'rclpy' else LeanExecutor()
    try:
        rclpy.spin(node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def ping(variant, n):
    """Round trips [ms] and the echo's CPU per message [us]."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    child = subprocess.Popen([sys.executable, __file__, '--echo', variant])
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('bench_ping', context=context)
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(Odometry, 'ping', qos)
        msg = Odometry()
        msg.pose.pose.orientation.w = 1.0
        payload = serialize_message(msg)
        rtt, sent = [], [0.0]

        def on_pong(_data):
            rtt.append(time.perf_counter() - sent[0])
            if len(rtt) < n:
                sent[0] = time.perf_counter()
                pub.publish(payload)

        node.create_subscription(Odometry, 'pong', on_pong, qos, raw=True)
        from quad_fntsmc.nodes.executor import LeanExecutor
        executor = LeanExecutor(context=context)
        executor.add_node(node)
        end = time.monotonic() + 30.0
        while pub.get_subscription_count() == 0 or node.count_publishers('pong') == 0:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > end:
                raise RuntimeError('echo node not discovered within 30 s')
        time.sleep(0.5)
        cpu0 = _cpu_s(child.pid)
        sent[0] = time.perf_counter()
        pub.publish(payload)
        end = time.monotonic() + 120.0
        while len(rtt) < n and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        cpu = _cpu_s(child.pid) - cpu0
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        child.terminate()
        child.wait(10)
    ms = np.array(rtt[10:]) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 99)), cpu / max(len(rtt), 1) * 1e6


def _cpu_s(pid):
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--n', type=int, default=3000, help='round trips per variant')
    p.add_argument('--echo', choices=VARIANTS, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.echo:
        echo(args.echo)
        return 0
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.path.insert(0, str(REPO))
    print(f'| {"variant":10s} | {"RTT p50 [ms]":>12s} | {"RTT p99 [ms]":>12s} | '
          f'{"echo CPU/msg [us]":>17s} |')
    print(f'|{"-" * 12}|{"-" * 14}|{"-" * 14}|{"-" * 19}|')
    for variant in VARIANTS:
        p50, p99, cpu = ping(variant, args.n)
        print(f'| {variant:10s} | {p50:12.3f} | {p99:12.3f} | {cpu:17.0f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
