"""diagnostic_msgs/DiagnosticArray for the nodes (one status per node, name = node FQN)."""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import PublisherEventCallbacks

from quad_fntsmc.nodes import qos

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def publisher(node):
    """The node's ``diagnostics`` publisher, without rclpy's default QoS-event handlers (each
    handler costs every executor iteration of the hot loop; a subscriber with an incompatible QoS
    reports it on its own side)."""
    return node.create_publisher(DiagnosticArray, 'diagnostics', qos.diagnostics_publisher(),
                                 event_callbacks=PublisherEventCallbacks(
                                     use_default_callbacks=False))


def diagnostic_array(node, level, message, values, stamp=None):
    """One-status DiagnosticArray; ``values`` is a mapping (formatted with ``str``/``%g``)."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp if stamp is not None else node.get_clock().now().to_msg()
    st = DiagnosticStatus(level=level, name=node.get_fully_qualified_name(), message=message,
                          hardware_id=node.get_namespace())
    st.values = [KeyValue(key=str(k), value=format_value(v)) for k, v in values.items()]
    msg.status = [st]
    return msg


def format_value(v):
    """A diagnostics value as text: true/false, floats with 6 significant digits."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def parse(msg):
    """{key: value string} plus 'level' and 'message' of the first status (for tests/tools)."""
    st = msg.status[0]
    out = {kv.key: kv.value for kv in st.values}
    out['level'] = int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else \
        int(st.level)
    out['message'] = st.message
    out['name'] = st.name
    return out
