#!/usr/bin/env python3
"""The floor of one message hop between two rclpy processes on this machine (not a test).

A minimal echo node (std_msgs/Float64, RELIABLE, depth 5) in a child process and a pinger here;
prints the round-trip p50/p99 over 3000 exchanges. The node graph's own per-hop cost is compared
with this in the README. Usage: ``python benchmarks/bench_rclpy_floor.py``.
"""

import os
import subprocess
import sys
import time

import numpy as np

ECHO = '''
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
rclpy.init()
node = Node('echo')
qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(Float64, 'pong', qos)
node.create_subscription(Float64, 'ping', pub.publish, qos)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''


def main(n=3000):
    """Run the echo child, ping it ``n`` times, print the round-trip figures."""
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64
    child = subprocess.Popen([sys.executable, '-c', ECHO])
    try:
        rclpy.init()
        node = Node('ping')
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(Float64, 'ping', qos)
        rtt, sent = [], [0.0]

        def on_pong(_msg):
            rtt.append(time.perf_counter() - sent[0])
            if len(rtt) < n:
                sent[0] = time.perf_counter()
                pub.publish(Float64(data=1.0))

        node.create_subscription(Float64, 'pong', on_pong, qos)
        end = time.monotonic() + 20.0
        while pub.get_subscription_count() == 0 or node.count_publishers('pong') == 0:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > end:
                raise RuntimeError('echo node not discovered within 20 s')
        time.sleep(0.5)
        sent[0] = time.perf_counter()
        pub.publish(Float64(data=1.0))
        end = time.monotonic() + 60.0
        while len(rtt) < n and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        ms = np.array(rtt[10:]) * 1e3
        print(f'rclpy round trip over {ms.size} exchanges: p50 {np.median(ms):.3f} ms, '
              f'p99 {np.percentile(ms, 99):.3f} ms (one hop ~ half)')
        node.destroy_node()
        rclpy.try_shutdown()
    finally:
        child.terminate()
        child.wait(10)


if __name__ == '__main__':
    main()
