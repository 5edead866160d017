"""Changing the trajectory kind of a started trajectory node (in-process, real time): the node
flies a minimum-jerk transfer from where the reference stands onto the new kind, and ``~/path``
(sampled over ``path.horizon_s``, 20 s by default) shows the transfer, then the new kind."""

import numpy as np
from rclpy.parameter import Parameter

from quad_fntsmc.core import layout as L
from quad_fntsmc.core.trajectory import make_trajectory
from quad_fntsmc.nodes.trajectory_node import TrajectoryNode

MS = 1_000_000


def test_kind_change_after_start_transfers_and_publishes_the_path(rclpy_context):
    node = TrajectoryNode(parameter_overrides=[
        Parameter('kind', value='hover'), Parameter('hover.position', value=[0.0, 0.0, 1.0])])
    paths = []
    node.path_pub.publish = paths.append
    try:
        for k in range(50):                                   # 0.5 s of hover at 100 Hz
            node._publish(k * 10 * MS, 10 * MS)
        result = node.set_parameters_atomically([
            Parameter('kind', value='circle'), Parameter('circle.center', value=[0.0, 0.0, 1.0]),
            Parameter('circle.radius', value=1.0)])
        assert result.successful, result.reason
        switch = node.source
        t_switch = switch.after.t0
        assert 0.49 + 0.5 <= t_switch <= 0.49 + 10.0          # a transfer of 0.5 s or more
        # the path covers the transfer, then the circle, and each matches its own piece
        t = 0.49 + np.linspace(0.0, node.path_horizon_s, 200)
        r = switch.sample(t)
        assert r.shape == (200, L.REF_SIZE) and np.isfinite(r).all()
        circle = make_trajectory('circle', center=[0.0, 0.0, 1.0], radius=1.0, omega=0.5,
                                 t0=t_switch)
        after = t >= t_switch
        assert np.allclose(r[after], circle.sample(t[after]), atol=1e-9)
        assert np.allclose(r[~after], [switch.transfer.sample(x) for x in t[~after]], atol=1e-9)
        assert np.allclose(r[0, L.RP], [0.0, 0.0, 1.0], atol=1e-6)   # it starts at the hover
        assert len(paths) == 2                                # the first source, then this one
        # the published reference follows the transfer onto the circle
        for k in range(50, int(t_switch * 100) + 100):
            node._publish(k * 10 * MS, 10 * MS)
        assert np.allclose(node.current, circle.sample(node.t_last_ns * 1e-9), atol=1e-9)
    finally:
        node.destroy_node()
