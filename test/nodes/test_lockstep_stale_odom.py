"""Lockstep, in-process: an odometry message stamped before the last answered step (and not one
of the answers kept for re-sends) is dropped and counted, and the loop goes on answering. Kept,
it stopped the attitude controller for good: the loop runs the oldest odometry first and waits
for the setpoint standing at it, which had already been forgotten (found by fuzzing)."""

from rclpy.parameter import Parameter

from quad_fntsmc.core.types import State
from quad_fntsmc.nodes import conversions as C
from quad_fntsmc.nodes.attitude_controller_node import AttitudeControllerNode
from quad_fntsmc.nodes.failsafe import level_setpoint

STEP = 2_000_000    # ns, 500 Hz


def test_an_odometry_older_than_the_last_answer_is_dropped_not_blocking(rclpy_context):
    node = AttitudeControllerNode(parameter_overrides=[Parameter('lockstep', value=True)])
    answers = []
    node.pub.publish = answers.append
    sp = level_setpoint(0.0, node.hover)
    try:
        def step(k):
            node._on_input(C.setpoint_cdr(sp, k * STEP, STEP))
            node._on_odom(C.odometry_cdr(State(), k * STEP))
        for k in range(10):
            step(k)
        assert len(answers) == 10 and node.stale == 0
        node._on_odom(C.odometry_cdr(State(), 3 * STEP))        # a re-sent step: its answer
        assert len(answers) == 11 and answers[-1] is answers[3]
        node._on_odom(C.odometry_cdr(State(), 4 * STEP + STEP // 2))   # never a step: stale
        assert len(answers) == 11 and node.stale == 1
        for k in range(10, 20):
            step(k)
        assert len(answers) == 21, f'{len(answers) - 11} of 10 later steps answered'
        assert node.stale == 1 and node.dropped == node.malformed == 0
    finally:
        node.destroy_node()
