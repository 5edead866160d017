"""LeanExecutor: the callbacks a node uses all run (subscriptions raw and decoded, timers,
parameter services, coroutines, entities created while spinning), in order, and it stops."""

import threading
import time

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import Float64

from quad_fntsmc.nodes.executor import LeanExecutor


class Spinner:
    """An executor (``make()``, default LeanExecutor) spinning ``node`` in a background thread."""

    def __init__(self, node, make=LeanExecutor):
        self.executor = make()
        self.executor.add_node(node)
        self.stop = False
        self.errors = []
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            while not self.stop:
                self.executor.spin_once(timeout_sec=0.05)
        except Exception as exc:   # noqa: BLE001 - reported by the test
            self.errors.append(exc)

    def close(self):
        self.stop = True
        self.thread.join(5.0)
        assert not self.thread.is_alive()
        self.executor.shutdown()
        assert not self.errors, self.errors


def _wait(predicate, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def _fallback():
    """What ``make_executor`` gives on an rclpy the lean executor was not written for."""
    from quad_fntsmc.nodes.common import make_executor
    return make_executor(version='9.0.0')


@pytest.fixture(params=['lean', 'fallback'])
def pair(rclpy_context, request):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    tag = f'{int(time.monotonic() * 1e6) % 10 ** 8}'
    lean = rclpy.create_node(f'lean_{tag}')
    other = rclpy.create_node(f'other_{tag}')
    ex = SingleThreadedExecutor()
    ex.add_node(other)
    stop = [False]
    thread = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05)
                                              for _ in iter(lambda: stop[0], True)], daemon=True)
    thread.start()
    spinner = Spinner(lean, LeanExecutor if request.param == 'lean' else _fallback)
    yield lean, other, tag
    spinner.close()
    stop[0] = True
    thread.join(5.0)
    lean.destroy_node()
    other.destroy_node()


def test_subscriptions_timers_and_late_entities(pair):
    lean, other, tag = pair
    got, raw, async_got = [], [], []
    pub = other.create_publisher(Float64, f'in_{tag}', 10)
    lean.create_subscription(Float64, f'in_{tag}', lambda m: got.append(m.data), 10)
    lean.create_subscription(Float64, f'in_{tag}', raw.append, 10, raw=True)

    async def on_async(msg):
        async_got.append(msg.data)
    lean.create_subscription(Float64, f'in_{tag}', on_async, 10)
    ticks = []
    lean.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    assert _wait(lambda: pub.get_subscription_count() == 3)
    for i in range(50):
        pub.publish(Float64(data=float(i)))
        time.sleep(0.002)
    assert _wait(lambda: len(got) == 50 and len(raw) == 50 and len(async_got) == 50)
    assert got == async_got == [float(i) for i in range(50)]
    assert all(isinstance(b, bytes) and len(b) == 12 for b in raw)    # 4 header + 8 double
    assert _wait(lambda: len(ticks) >= 20)
    gaps = [b - a for a, b in zip(ticks, ticks[1:])]
    assert 0.005 < sorted(gaps)[len(gaps) // 2] < 0.02                 # ~10 ms timer
    # a subscription created while spinning is picked up
    late = []
    lean.create_subscription(Float64, f'late_{tag}', lambda m: late.append(m.data), 10)
    pub2 = other.create_publisher(Float64, f'late_{tag}', 10)
    assert _wait(lambda: pub2.get_subscription_count() == 1)
    pub2.publish(Float64(data=7.0))
    assert _wait(lambda: late == [7.0])


def test_a_destroyed_timer_never_fires_again(pair):
    """A one-shot timer that destroys itself and creates an entity, and takes longer than its
    period, ran twice on the lean executor (its handle stayed in the pass after)."""
    lean, other, tag = pair
    calls = []

    def once():
        calls.append(time.monotonic())
        lean.destroy_timer(timer)
        lean.create_publisher(Float64, f'made_{tag}', 10)
        time.sleep(0.005)           # past the 1 ms period: due again in the next pass
    timer = lean.create_timer(0.001, once)
    assert _wait(lambda: len(calls) >= 1)
    time.sleep(0.3)
    assert len(calls) == 1, calls


def test_parameter_service_refuses_and_applies(pair):
    lean, other, _tag = pair
    lean.declare_parameter('gain', 1.0)
    lean.add_on_set_parameters_callback(
        lambda ps: SetParametersResult(successful=all(p.value > 0 for p in ps),
                                       reason='gain must be > 0'))
    client = other.create_client(SetParameters, f'/{lean.get_name()}/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)

    def set_gain(value):
        req = SetParameters.Request(parameters=[ParameterMsg(
            name='gain', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                              double_value=value))])
        future = client.call_async(req)
        assert _wait(future.done)
        return future.result().results[0]

    bad = set_gain(-2.0)
    assert not bad.successful and bad.reason == 'gain must be > 0'
    assert lean.get_parameter('gain').value == 1.0
    assert set_gain(3.5).successful
    assert lean.get_parameter('gain').value == 3.5


def test_qos_events_reach_their_callbacks(pair):
    """QoS events (the executor adds rclpy's EventHandlers' raw handles itself): a publisher's
    ``matched`` count follows a subscriber coming and going, and a reliable subscription
    reports the best-effort publisher it cannot match."""
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    lean, other, tag = pair
    matched, incompatible = [], []
    lean.create_publisher(Float64, f'out_{tag}', 10, event_callbacks=PublisherEventCallbacks(
        matched=lambda st: matched.append(st.current_count), use_default_callbacks=False))
    sub = other.create_subscription(Float64, f'out_{tag}', lambda _m: None, 10)
    assert _wait(lambda: matched == [1]), matched
    other.destroy_subscription(sub)
    assert _wait(lambda: matched == [1, 0]), matched
    lean.create_subscription(
        Float64, f'be_{tag}', lambda _m: None,
        QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE),
        event_callbacks=SubscriptionEventCallbacks(
            incompatible_qos=lambda st: incompatible.append(st.total_count)))
    other.create_publisher(Float64, f'be_{tag}',
                           QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert _wait(lambda: incompatible and incompatible[-1] >= 1), incompatible


@pytest.mark.parametrize('version,lean', [(None, True), ('7.1.9', True), ('7.2.0', False),
                                          ('8.0.1', False), ('', False)])
def test_make_executor_checks_the_rclpy_version(rclpy_context, capfd, version, lean):
    """The lean executor on the rclpy it was written for (Jazzy's 7.1), rclpy's own with a
    warning on any other (or an unknown) version."""
    from rclpy.executors import SingleThreadedExecutor

    from quad_fntsmc.nodes.common import make_executor
    from quad_fntsmc.nodes.executor import rclpy_version
    if version is None:
        assert rclpy_version().startswith('7.1.')         # the rclpy the suite runs on
    ex = make_executor(version=version)
    try:
        err = capfd.readouterr().err
        if lean:
            assert type(ex) is LeanExecutor and 'warning' not in err
        else:
            assert type(ex) is SingleThreadedExecutor
            assert 'lean executor was written for' in err and 'SingleThreadedExecutor' in err
    finally:
        ex.shutdown()
