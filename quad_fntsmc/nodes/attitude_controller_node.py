"""attitude_controller node: attitude setpoint + odometry in, thrust + torque (WrenchStamped) out.

Thin wrapper of ``core.controllers.make_attitude_controller`` (docs/interfaces.md). Real time: on
each ``odom`` (``trigger: odom``, at most ``rate_hz``) or a ``rate_hz`` timer, on the latest
inputs. Lockstep: runs on ``odom`` t_k with the setpoint that stands at t_k (stamped t_k, or an
earlier one whose ``time_from_start`` reaches past t_k) and publishes ``wrench_cmd`` stamped t_k.
Failsafes: LEVEL_DESCENT (setpoint stale), BLIND_DESCENT (odometry stale or invalid).
"""

import numpy as np
from geometry_msgs.msg import WrenchStamped

from quad_fntsmc.core.controllers import make_attitude_controller
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.nodes import conversions as C
from quad_fntsmc.nodes.common import decode_input, run, standing
from quad_fntsmc.nodes.controller_node import (ADAPT_SETTING, CLOCK_STALL_SETTING, ControllerNode,
                                               land_setting, timeout_setting)
from quad_fntsmc.nodes.failsafe import AttitudeMode as M, level_setpoint
from quad_fntsmc.nodes.params import declare

OUTPUTS = ('wrench',)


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
    OUTPUT = (WrenchStamped, 'wrench_cmd')
    FRAME = C.BODY_FRAME
    INPUT = ('attitude_setpoint', 'setpoint')
    MODES = M
    TRIGGER = 'odom'

    def __init__(self):
        super().__init__('attitude_controller')
        self.sp = None

    def _declare_extra(self):
        self.output = declare(self, 'output', 'wrench', "what the loop commands: 'wrench' "
                              "(thrust + torque on wrench_cmd, for the plant's mixer) or 'rates' "
                              '(body rates + thrust on rates_cmd, for an autopilot rate loop)',
                              read_only=True)
        if self.output not in OUTPUTS:
            msg = f'output: {self.output!r} is not one of {list(OUTPUTS)}'
            raise ConfigError(msg)

    # ----- inputs ----------------------------------------------------------------------------
    def _on_odom(self, buf):
        stamp, state = decode_input(self, C.state_from_odometry_cdr, buf)
        if state is None:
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
            self.mode.set(M.BLIND_DESCENT, now, f'odometry age {self.odom_wd.age(now):.2f} s')
        elif not self.input_wd.fresh(now):
            self.mode.set(M.LEVEL_DESCENT, now, f'setpoint age {self.input_wd.age(now):.2f} s')
        else:
            self.mode.set(M.NOMINAL, now)
        return self.mode.mode

    def _step(self, t, stamp_ns, state, sp):
        if state is None or self.input_wd.last is None:
            return      # not started: no odometry or no setpoint yet
        mode = self._update_mode()
        descent = self.cfg.land_thrust_factor * self.hover
        cmd = None
        if mode == M.NOMINAL:
            cmd = self.ctrl.update(t, state, sp, adapt=bool(self.cfg.adapt))
        elif mode == M.LEVEL_DESCENT:
            cmd = self.ctrl.update(t, state, level_setpoint(C.quaternion_yaw(state.quaternion),
                                                            descent), adapt=False)
        if cmd is not None:
            self.rate.tick(t)
        if cmd is None or not cmd.valid or not C.finite(cmd.thrust, cmd.torque):
            if cmd is not None:
                self.invalid += 1
            thrust, torque, cmd = descent, np.zeros(3), None
        else:
            thrust, torque = cmd.thrust, cmd.torque
        msg = C.wrench_cdr(thrust, torque, stamp_ns)
        self.pub.publish(msg)
        if self.lockstep:
            self._answer(stamp_ns, msg)
        self.side.publish(cmd, stamp_ns)


def main(args=None):
    """Entry point ``ros2 run quad_fntsmc attitude_controller``."""
    raise SystemExit(run(AttitudeControllerNode, args))


if __name__ == '__main__':
    main()
