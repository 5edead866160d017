"""attitude_controller node: attitude setpoint + odometry in, thrust + torque (``wrench_cmd``) or
thrust + body rates (``rates_cmd``) out.

Thin wrapper of ``core.controllers.make_attitude_controller`` (docs/interfaces.md). ``output``
picks what the loop commands: ``wrench`` (the half's ``update``: thrust [N] + torque [N m] as a
WrenchStamped, for the plant's mixer) or ``rates`` (the half's ``rates``: thrust [N] + body rate
[rad/s FLU] as a MultiDOFJointTrajectory laid out as ``attitude_setpoint``, for an autopilot's
rate loop; the rotation is the attitude aimed at, informational). Real time: on each ``odom``
(``trigger: odom``, at most ``rate_hz``) or a ``rate_hz`` timer, on the latest inputs, stamped
with the odometry it answers (timer: node time). Lockstep: runs on ``odom`` t_k with the setpoint
that stands at t_k (stamped t_k, or an earlier one whose ``time_from_start`` reaches past t_k)
and publishes the command stamped t_k. Failsafes: LEVEL_DESCENT (setpoint stale: level attitude
at the current yaw through the same law, land thrust), BLIND_DESCENT (odometry stale or invalid,
or an invalid core output: zero torque / zero rates, land thrust).
"""

from typing import Callable, NamedTuple

import numpy as np
from geometry_msgs.msg import WrenchStamped
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_fntsmc.core.controllers import RATE_OUTPUT_NAMES, make_attitude_controller
from quad_fntsmc.core.types import AttitudeSetpoint, State
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.nodes import conversions as C
from quad_fntsmc.nodes.common import decode_input, run, standing
from quad_fntsmc.nodes.controller_node import (ADAPT_SETTING, CLOCK_STALL_SETTING, ControllerNode,
                                               land_setting, timeout_setting)
from quad_fntsmc.nodes.failsafe import AttitudeMode as M, level_setpoint
from quad_fntsmc.nodes.params import declare

_ZERO3 = np.zeros(3)


def _rates_cdr(thrust, body_rate, q_d, stamp_ns):
    """``rates_cmd`` bytes: thrust [N], body rate (3,) [rad/s FLU], attitude q_d (x, y, z, w)
    (informational), standing for this step only."""
    return C.setpoint_cdr(AttitudeSetpoint(thrust, q_d, body_rate, _ZERO3, True), stamp_ns, 0)


class Output(NamedTuple):
    """What the loop commands: the topic, the core law and how its command goes out.

    Attributes:
        msg_type, topic: the published stream.
        law: the AttitudeController method, ``update`` (-> Command) or ``rates``
            (-> RatesCommand).
        vector: the command's 3-vector next to the thrust: ``torque`` [N m] or ``body_rate``
            [rad/s], both body FLU (zero in BLIND_DESCENT).
        encode: (thrust [N], vector (3,), q_d (4,), stamp ns) -> CDR bytes.
        side: the command carries the estimator side streams (fhat, s, weight_norm).
    """

    msg_type: type
    topic: str
    law: str
    vector: str
    encode: Callable
    side: bool


OUTPUTS = {
    'wrench': Output(WrenchStamped, 'wrench_cmd', 'update', 'torque',
                     lambda thrust, torque, _q, ns: C.wrench_cdr(thrust, torque, ns), True),
    'rates': Output(MultiDOFJointTrajectory, 'rates_cmd', 'rates', 'body_rate', _rates_cdr,
                    False),
}
"""The ``output`` choices (the plant's command levels ``wrench`` and ``rates``)."""


class AttitudeControllerNode(ControllerNode):
    """Attitude loop of the cascade (input ``attitude_setpoint``, watched as ``setpoint``)."""

    RUNTIME = [
        ADAPT_SETTING,
        timeout_setting('odom_timeout_s', 'odometry', 'BLIND_DESCENT'),
        timeout_setting('setpoint_timeout_s', 'setpoint', 'LEVEL_DESCENT'),
        land_setting('failsafe descent'),
        CLOCK_STALL_SETTING,
    ]
    MAKE = staticmethod(make_attitude_controller)
    RATE = ('control_rate_hz', 500.0, 'attitude loop rate [Hz] in real-time mode (lockstep: '
            'every step)', 5000.0)
    OUTPUT = (WrenchStamped, 'wrench_cmd')      # per instance: the chosen output's stream
    FRAME = C.BODY_FRAME
    INPUT = ('attitude_setpoint', 'setpoint')
    MODES = M
    TRIGGER = 'odom'

    def __init__(self, **node_kwargs):
        super().__init__('attitude_controller', **node_kwargs)
        self.sp = None
        self.law = getattr(self.ctrl, self.out.law)
        if self.out.law == 'rates' and self.ctrl.name not in RATE_OUTPUT_NAMES:
            # the core refuses it on the first step: refuse at start-up, with its reason
            self.law(0.0, State(), level_setpoint(0.0, self.hover))

    def _declare_extra(self):
        output = declare(self, 'output', 'wrench', "what the loop commands: 'wrench' "
                         "(thrust + torque on wrench_cmd, for the plant's mixer) or 'rates' "
                         '(body rates + thrust on rates_cmd, for an autopilot rate loop)',
                         read_only=True)
        if output not in OUTPUTS:
            msg = f'output: {output!r} is not one of {list(OUTPUTS)}'
            raise ConfigError(msg)
        self.out = OUTPUTS[output]
        self.OUTPUT = (self.out.msg_type, self.out.topic)

    # ----- inputs ----------------------------------------------------------------------------
    def _on_odom(self, buf):
        stamp, state = decode_input(self, C.state_from_odometry_cdr, buf)
        if state is None or not self._new_odom(stamp):
            return
        self.state = state
        self.odom_wd.feed(self.clock.now())
        if self.lockstep:
            self._lockstep(self.odoms, stamp, state)
        elif self._run_on_odom(stamp):
            self._step(self.last_run_ns * 1e-9, stamp, state, self.sp)

    def _on_input(self, buf):
        stamp, held = decode_input(self, C.setpoint_from_cdr, buf)
        if held is None:
            return
        self.sp = held[0]
        self.input_wd.feed(self.clock.now())
        if self.lockstep:
            self._lockstep(self.inputs, stamp, held)

    def _lockstep(self, store, ns, value):
        if not self._keep(store, ns, value):
            return
        for t in sorted(self.odoms):
            sp = standing(self.inputs, t)
            if sp is None:
                return      # steps run in order: wait for the position loop's setpoint
            self._step(t * 1e-9, t, self.odoms[t], sp)

    def _on_timer(self):
        ns = self.get_clock().now().nanoseconds
        if self._timer_due(ns):
            self._step(ns * 1e-9, ns, self.state, self.sp)

    # ----- loop ------------------------------------------------------------------------------
    def _update_mode(self):
        now = self._now()
        if not self.odom_wd.fresh(now):
            self.mode.stale(M.BLIND_DESCENT, now, self.odom_wd, 'odometry')
        elif not self.input_wd.fresh(now):
            self.mode.stale(M.LEVEL_DESCENT, now, self.input_wd, 'setpoint')
        else:
            self.mode.set(M.NOMINAL, now)
        return self.mode.mode

    def _step(self, t, stamp_ns, state, sp):
        if state is None or self.input_wd.last is None:
            return      # not started: no odometry or no setpoint yet
        mode = self._update_mode()
        descent = self.cfg.land_thrust_factor * self.hover
        target = cmd = None
        if mode == M.NOMINAL:
            target, adapt = sp, bool(self.cfg.adapt)
        elif mode == M.LEVEL_DESCENT:
            target, adapt = level_setpoint(C.quaternion_yaw(state.quaternion), descent), False
        if target is not None:
            cmd = self.law(t, state, target, adapt=adapt)
            self.rate.tick(t)
        vector = None if cmd is None else getattr(cmd, self.out.vector)
        if cmd is None or not cmd.valid or not C.finite(cmd.thrust, vector):
            if cmd is not None:
                self.invalid += 1
            # zero torque / zero rates: the attitude it has (informational on rates_cmd)
            thrust, vector, q_d, cmd = descent, _ZERO3, state.quaternion, None
        else:
            thrust, q_d = cmd.thrust, target.quaternion
        msg = self.out.encode(thrust, vector, q_d, stamp_ns)
        self.pub.publish(msg)
        if self.lockstep:
            self._answer(stamp_ns, msg)
        self.side.publish(cmd if self.out.side else None, stamp_ns)


def main(args=None):
    """Entry point ``ros2 run quad_fntsmc attitude_controller``."""
    raise SystemExit(run(AttitudeControllerNode, args))


if __name__ == '__main__':
    main()
