"""The trajectory node's lockstep publishing, in-process: one reference per period of its rate,
ahead of /clock, each standing until the next (time_from_start); a lost tick does not skip one,
a repeated tick re-sends them from the one that stands at it."""

import numpy as np
import pytest
from rclpy.parameter import Parameter

from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.core.trajectory import make_trajectory
from quad_fntsmc.nodes import cdr, conversions as C
from quad_fntsmc.nodes.common import standing
from quad_fntsmc.nodes.trajectory_node import TrajectoryNode

MS = 1_000_000


class _Recorder:
    def __init__(self):
        self.stamps, self.refs, self.holds = [], {}, {}

    def publish(self, data):
        stamp, (ref, hold_ns) = C.reference_held_from_cdr(data)
        self.stamps.append(stamp)
        self.refs[stamp], self.holds[stamp] = ref, hold_ns


def _node(rate_hz):
    params = [Parameter('lockstep', value=True), Parameter('scenario', value='helix')]
    if rate_hz is not None:
        params.append(Parameter('rate_hz', value=rate_hz))
    n = TrajectoryNode(parameter_overrides=params)
    n.pub = _Recorder()
    return n


@pytest.fixture
def node(rclpy_context):
    n = _node(None)       # helix: position loop (and so the reference) at 500 Hz, ticks 2 ms
    yield n
    n.destroy_node()


@pytest.fixture
def node100(rclpy_context):
    n = _node(100.0)      # a 100 Hz position loop: a reference every 5th tick
    yield n
    n.destroy_node()


def _tick(node, ms):
    node._on_clock(cdr.encode_clock(ms * MS))


def test_references_run_ahead_on_the_tick_grid(node):
    lookahead = node.lookahead
    assert lookahead == 4
    assert node.rate_hz == get_scenario('helix').position_rate_hz == 500.0
    for ms in (0, 2, 4, 6):
        _tick(node, ms)
    # t0 alone, then every 2 ms step up to 4 steps past the tick: each stamp exactly once
    assert node.pub.stamps == [ms * MS for ms in range(0, 6 + 2 * lookahead + 1, 2)]
    sc = get_scenario('helix')
    traj = make_trajectory(sc.trajectory_kind, **sc.trajectory_params, t0=0.0)
    for stamp, ref in node.pub.refs.items():
        assert np.allclose(ref.position, traj.sample(stamp * 1e-9)[:3], atol=1e-12)
        assert node.pub.holds[stamp] == 2 * MS      # it stands until the next one


def test_one_reference_per_position_period(node100):
    for ms in range(0, 42, 2):
        _tick(node100, ms)
    # every 10 ms, up to 4 tick spacings (8 ms) past the last tick (40 ms)
    assert node100.pub.stamps == [ms * MS for ms in range(0, 41, 10)]
    _tick(node100, 42)
    assert node100.pub.stamps[-1] == 50 * MS
    for stamp in node100.pub.stamps:
        assert node100.pub.holds[stamp] == 10 * MS
        # what the position loop reads at its due steps and in between
        held = {k: (r, node100.pub.holds[k]) for k, r in node100.pub.refs.items()}
        assert standing(held, stamp) is node100.pub.refs[stamp]
        assert standing(held, stamp + 8 * MS) is node100.pub.refs[stamp]


def test_a_sparse_clock_is_covered_by_the_lookahead(node):
    """/clock at 100 Hz (plant clock_rate_hz), references at 500 Hz: each tick publishes every
    2 ms stamp up to 4 tick spacings (40 ms) ahead."""
    for ms in (0, 10, 20):
        _tick(node, ms)
    assert node.pub.stamps == [ms * MS for ms in range(0, 20 + 40 + 1, 2)]


def test_lost_and_repeated_ticks(node):
    for ms in (0, 2, 4, 8):          # the tick of 6 ms never arrives
        _tick(node, ms)
    assert node.pub.stamps == [ms * MS for ms in range(0, 16 + 1, 2)]   # no step skipped
    n = len(node.pub.stamps)
    _tick(node, 8)                   # the plant re-sends step 8 ms (a stall): from 8 ms on once
    # more, and one span (8 ms) further
    assert node.pub.stamps[n:] == [ms * MS for ms in range(8, 24 + 1, 2)]
    n = len(node.pub.stamps)
    _tick(node, 10)
    assert node.pub.stamps[n:] == []     # up to 18 ms: out already
    _tick(node, 18)
    assert node.pub.stamps[n:] == [26 * MS]


def test_repeated_tick_between_references_resends_from_the_standing_one(node100):
    for ms in (0, 2, 4, 6):
        _tick(node100, ms)
    # the first tick: 4 reference periods ahead (the spacing is not known yet)
    assert node100.pub.stamps == [ms * MS for ms in range(0, 40 + 1, 10)]
    n = len(node100.pub.stamps)
    _tick(node100, 6)                # re-sent step 6 ms: the reference of 0 ms stands there
    assert node100.pub.stamps[n:] == [ms * MS for ms in range(0, 50 + 1, 10)]


def test_a_stall_between_sparse_ticks_heals(rclpy_context):
    """References at 1 kHz, /clock at 100 Hz: the first tick reaches 4 ms ahead only, so step
    5 ms stalls; each re-sent tick (the plant's lockstep_resend_s) reaches one span further,
    until the next tick (10 ms), from which on the spacing is known."""
    n = _node(1000.0)
    try:
        _tick(n, 0)
        assert n.pub.stamps[-1] == 4 * MS
        _tick(n, 0)
        assert n.pub.stamps[-1] == 8 * MS
        _tick(n, 0)
        assert n.pub.stamps[-1] == 12 * MS      # step 10 ms can run: the plant's tick
        _tick(n, 10)
        assert n.pub.stamps[-1] == 50 * MS
        assert sorted(set(n.pub.stamps)) == [ms * MS for ms in range(0, 51)]
    finally:
        n.destroy_node()


def test_restart_of_the_clock_restarts_the_grid(node100):
    for ms in range(0, 22, 2):
        _tick(node100, ms)
    _tick(node100, 1000)             # a jump (the plant restarted elsewhere): a new grid there
    assert node100.pub.stamps[-1] == 1000 * MS
    _tick(node100, 1002)
    assert node100.pub.stamps[-2:] == [1000 * MS, 1010 * MS]


@pytest.mark.parametrize('scenario', ['hover', 'step', 'circle', 'figure8', 'waypoints'])
def test_every_scenario_kind_builds_the_cores_trajectory(rclpy_context, scenario):
    """The node's trajectory of each scenario is the core's (the optional arrays it leaves unset,
    such as ``waypoints.durations``, are left to the core: an uninitialised parameter is not an
    error)."""
    sc = get_scenario(scenario)
    n = TrajectoryNode(parameter_overrides=[  # as the launcher starts it (kind given too)
        Parameter('lockstep', value=True), Parameter('scenario', value=scenario),
        Parameter('kind', value=sc.trajectory_kind)])
    try:
        t = np.linspace(0.0, sc.duration, 201)
        # the node starts its trajectory at its own t = 0 (the scenario's t0 is the offline
        # simulator's); the rest of the parameters are the scenario's
        params = {k: v for k, v in sc.trajectory_params.items() if k != 't0'}
        core = make_trajectory(sc.trajectory_kind, **params)
        assert np.allclose(n.trajectory.sample(t), core.sample(t), atol=1e-9)
    finally:
        n.destroy_node()
