"""The trajectory node's lockstep publishing, in-process: references ahead of /clock on the tick
grid, a lost tick does not skip a step, a repeated tick re-sends that step's reference."""

import numpy as np
import pytest
from rclpy.parameter import Parameter

from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.core.trajectory import make_trajectory
from quad_fntsmc.nodes import cdr, conversions as C
from quad_fntsmc.nodes.trajectory_node import TrajectoryNode

MS = 1_000_000


class _Recorder:
    def __init__(self):
        self.stamps, self.refs = [], {}

    def publish(self, data):
        stamp, ref = C.reference_from_cdr(data)
        self.stamps.append(stamp)
        self.refs[stamp] = ref


@pytest.fixture
def node(rclpy_context):
    n = TrajectoryNode(parameter_overrides=[Parameter('lockstep', value=True),
                                            Parameter('scenario', value='helix')])
    n.pub = _Recorder()
    yield n
    n.destroy_node()


def _tick(node, ms):
    node._on_clock(cdr.encode_clock(ms * MS))


def test_references_run_ahead_on_the_tick_grid(node):
    lookahead = node.lookahead
    assert lookahead == 4
    for ms in (0, 2, 4, 6):
        _tick(node, ms)
    # t0 alone, then every 2 ms step up to 4 steps past the tick: each stamp exactly once
    assert node.pub.stamps == [ms * MS for ms in range(0, 6 + 2 * lookahead + 1, 2)]
    sc = get_scenario('helix')
    traj = make_trajectory(sc.trajectory_kind, **sc.trajectory_params, t0=0.0)
    for stamp, ref in node.pub.refs.items():
        assert np.allclose(ref.position, traj.sample(stamp * 1e-9)[:3], atol=1e-12)


def test_lost_and_repeated_ticks(node):
    for ms in (0, 2, 4, 8):          # the tick of 6 ms never arrives
        _tick(node, ms)
    assert node.pub.stamps == [ms * MS for ms in range(0, 16 + 1, 2)]   # no step skipped
    n = len(node.pub.stamps)
    _tick(node, 8)                   # the plant re-sends step 8 ms
    assert node.pub.stamps[n:] == [8 * MS]
    _tick(node, 10)
    assert node.pub.stamps[n + 1:] == [18 * MS]
