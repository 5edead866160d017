"""Fuzzed parameter batches on the controller nodes (in-process, hypothesis): a batch with any
bad entry (a wrong type, a value out of range or NaN, an array of the wrong length, a name the
node does not have) is refused as a whole with a reason, and neither the parameters nor the
gains in use change; a good batch applies whole."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter

from quad_fntsmc.nodes.attitude_controller_node import AttitudeControllerNode
from quad_fntsmc.nodes.position_controller_node import PositionControllerNode

FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@pytest.fixture(scope='module', params=['position', 'attitude'])
def node(rclpy_context, request):
    n = PositionControllerNode() if request.param == 'position' else AttitudeControllerNode()
    yield n
    n.destroy_node()


def _snapshot(node):
    params = {name: node.get_parameter(name).value for name in node.gain_params.names}
    return (params, {g: {k: np.array(v, dtype=float) for k, v in grp.items()}
                     for g, grp in node.ctrl.gains.items()}, node.ctrl.params.copy())


def _same(a, b):
    pa, ga, ka = a
    pb, gb, kb = b
    assert pa.keys() == pb.keys()
    for k in pa:
        assert np.array_equal(np.asarray(pa[k], dtype=float), np.asarray(pb[k], dtype=float),
                              equal_nan=True), k
    for g in ga:
        for k in ga[g]:
            assert np.array_equal(ga[g][k], gb[g][k]), (g, k)
    assert np.array_equal(ka, kb)


def _spec(node, name):
    return node.gain_params._names[name][1]


@st.composite
def bad_entry(draw, node):
    """One parameter the node must refuse, and why."""
    names = node.gain_params.names
    kind = draw(st.sampled_from(['type', 'range', 'nonfinite', 'length', 'unknown']))
    if kind == 'unknown':
        return Parameter(draw(st.sampled_from(['fntsmc.k9', 'rbfnn.gama', 'nope', 'limits.x'])),
                         value=1.0), kind
    name = draw(st.sampled_from(names))
    spec = _spec(node, name)
    if kind == 'type':
        value = draw(st.sampled_from(['fast', ['a', 'b', 'c'], [True, False, True]]))
    elif kind == 'nonfinite':
        v = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        value = [v] * spec.size if spec.size > 1 else v
    elif kind == 'length':
        n = draw(st.sampled_from([k for k in (0, 1, 2, 4, 7) if k != spec.size]))
        value = [1.0] * n if n != 1 else [1.0]
        if spec.size == 1:
            value = [0.5, 0.5]
    else:
        over = draw(st.floats(1.0001, 1e6, allow_nan=False))
        v = spec.high * over + 1.0 if draw(st.booleans()) or spec.low <= -1e300 else \
            spec.low - abs(spec.low) * (over - 1.0) - 1.0
        value = [v] * spec.size if spec.size > 1 else v
        if spec.integer:
            value = int(round(v)) if spec.size == 1 else [int(round(v))] * spec.size
    return Parameter(name, value=value), kind


def _good(node, name):
    """A value of ``name`` the node accepts: its current one (or 1 % up for a scalar gain that
    is a plain number and stays in range)."""
    spec = _spec(node, name)
    cur = node.get_parameter(name).value
    if spec.size == 1 and not spec.integer and spec.low < cur * 1.01 <= spec.high:
        return Parameter(name, value=float(cur) * 1.01)
    return Parameter(name, value=cur)


@FUZZ
@given(data=st.data())
def test_a_batch_with_a_bad_entry_is_refused_whole(node, data):
    names = node.gain_params.names
    bad = data.draw(st.lists(bad_entry(node), min_size=1, max_size=3))
    good = [_good(node, n) for n in data.draw(st.lists(st.sampled_from(names), max_size=3,
                                                       unique=True))]
    batch = data.draw(st.permutations(good + [p for p, _ in bad]))
    before = _snapshot(node)
    try:
        result = node.set_parameters_atomically(batch)
    except ParameterNotDeclaredException as exc:
        assert any(kind == 'unknown' for _, kind in bad), exc
    else:
        assert not result.successful
        assert result.reason, 'a refusal names its reason'
    _same(before, _snapshot(node))


@FUZZ
@given(data=st.data())
def test_each_bad_parameter_alone_is_refused_with_a_reason(node, data):
    param, kind = data.draw(bad_entry(node))
    before = _snapshot(node)
    try:
        (result,) = node.set_parameters([param])
    except ParameterNotDeclaredException:
        assert kind == 'unknown'
    else:
        assert not result.successful and result.reason, (param.name, param.value, kind)
    _same(before, _snapshot(node))


def test_a_good_batch_applies_whole_and_reads_back(node):
    names = [n for n in node.gain_params.names if n.endswith('.k1') or n.endswith('.gamma')]
    if not names:
        pytest.skip('no k1/gamma gains on this controller')
    before = {n: np.array(node.get_parameter(n).value, dtype=float) for n in names}
    batch = [Parameter(n, value=list(before[n] * 0.9)) for n in names]
    assert node.set_parameters_atomically(batch).successful
    for n in names:
        group, gain = n.split('.')
        np.testing.assert_allclose(node.get_parameter(n).value, before[n] * 0.9)
        np.testing.assert_allclose(node.ctrl.gains[group][gain], before[n] * 0.9)
    assert node.set_parameters_atomically(
        [Parameter(n, value=list(before[n])) for n in names]).successful
