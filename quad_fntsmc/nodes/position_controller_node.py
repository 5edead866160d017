"""position_controller node: reference + odometry in, attitude + thrust setpoint out.

Thin wrapper of ``core.controllers.make_position_controller`` (docs/interfaces.md). Real time: a
timer at ``rate_hz`` runs the loop on the latest inputs (``trigger: timer``, the default), or
each ``odom`` does (``trigger: odom``, at most ``rate_hz``: over an autopilot, whose position
stream sets the pace). Lockstep: the loop runs when its period
is due and ``odom`` t_k and the ``reference`` that stands at t_k (stamped t_k, or earlier and held
past t_k by its ``time_from_start``) are both in; the setpoint stamped t_k carries in
``time_from_start`` how long it stands (until the next due step), so the attitude loop goes on
without waiting for this node in between. Failsafes: HOLD, BLIND_HOLD -> BLIND_LAND.

Prediction (``predict_lag_s`` > 0, set over an autopilot): the loop runs on the state predicted
(``core.predictor``) for the moment its setpoint takes effect, ``predict_lag_s`` after it
leaves, with the odometry's age (node time - stamp; 0 in lockstep) on top, and on the
reference at that moment.
"""


from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_fntsmc.core.controllers import make_position_controller
from quad_fntsmc.core.predictor import StatePredictor
from quad_fntsmc.core.types import Reference, State
from quad_fntsmc.nodes import cdr, conversions as C, diagnostics as D
from quad_fntsmc.nodes.common import DUE_TOLERANCE_NS, decode_input, run, standing
from quad_fntsmc.nodes.controller_node import (ADAPT_SETTING, CLOCK_STALL_SETTING, ControllerNode,
                                               land_setting, timeout_setting)
from quad_fntsmc.nodes.failsafe import PositionMode as M, level_setpoint


class PositionControllerNode(ControllerNode):
    """Position loop of the cascade (its input is ``reference``, watched as ``reference``)."""

    RUNTIME = [
        ADAPT_SETTING,
        timeout_setting('odom_timeout_s', 'odometry', 'BLIND_HOLD'),
        timeout_setting('reference_timeout_s', 'reference', 'HOLD'),
        ('hold_time_s', 2.0, 'BLIND_HOLD duration before BLIND_LAND [s]', 0.0, 600.0),
        land_setting('BLIND_LAND'),
        CLOCK_STALL_SETTING,
        ('predict_lag_s', 0.0, 'prediction: dead time from a setpoint leaving this node to the '
         "vehicle's acceleration following it (an autopilot's attitude loop and link) [s]; 0: "
         'no prediction', 0.0, 0.5),
        ('predict_max_s', 0.3, 'prediction: at most this far past the odometry stamp [s]', 0.0,
         1.0),
    ]
    MAKE = staticmethod(make_position_controller)
    RATE = ('position_rate_hz', 100.0, 'position loop rate [Hz] (lockstep: due every 1/rate_hz '
            'of sim time)', 2000.0)
    OUTPUT = (MultiDOFJointTrajectory, 'attitude_setpoint')
    FRAME = C.WORLD_FRAME
    INPUT = ('reference', 'reference')
    MODES = M

    def __init__(self, **node_kwargs):
        super().__init__('position_controller', **node_kwargs)
        self.ref = self.hold_ref = self.sp = None
        self.ref_ns = self.ref_hold_ns = 0
        self.yaw = 0.0
        self.next_due_ns = None
        self.state_ns = 0
        self.predictor = StatePredictor(self.cfg.predict_lag_s, self.cfg.predict_max_s)

    def _level(self, mode):
        return D.ERROR if mode == M.BLIND_LAND else super()._level(mode)

    # ----- inputs ----------------------------------------------------------------------------
    def _skip(self, buf, watchdog):
        """Lockstep: True for an input of a step the loop will not run (before the next due
        time, not a re-sent one); only its stamp is read (it still feeds the watchdog)."""
        if not self.lockstep or self.next_due_ns is None:
            return False
        try:
            stamp = cdr.decode_header_stamp(buf)
        except cdr.CdrError:
            return False            # the full decode counts it
        if stamp >= self.next_due_ns - DUE_TOLERANCE_NS or stamp in self.done:
            return False
        self.clock.observe(stamp)
        watchdog.feed(self.clock.now())
        return True

    def _on_odom(self, buf):
        if self._skip(buf, self.odom_wd):
            return
        stamp, state = decode_input(self, C.state_from_odometry_cdr, buf)
        if state is None or not self._new_odom(stamp):
            return
        self.state, self.state_ns = state, stamp
        self.yaw = C.quaternion_yaw(state.quaternion)
        self.odom_wd.feed(self.clock.now())
        if self.lockstep:
            self._lockstep(self.odoms, stamp, state)
        elif self._run_on_odom(stamp):
            # the sample's own time: the loop's dt follows the source's spacing (an autopilot's
            # 50 Hz stream), not the delivery jitter
            self._step(stamp * 1e-9, stamp, state, self._reference_at(stamp))

    def _on_input(self, buf):
        if self._skip(buf, self.input_wd):
            return
        stamp, held = decode_input(self, C.reference_held_from_cdr, buf)
        if held is None:
            return
        self.ref, self.ref_ns = held[0], stamp
        self.ref_hold_ns = max(held[1], self.period_ns)
        self.input_wd.feed(self.clock.now())
        if self.lockstep:
            self._lockstep(self.inputs, stamp, held)

    def _lockstep(self, store, ns, value):
        if not self._keep(store, ns, value):
            return
        for t in sorted(self.odoms):
            if self.next_due_ns is not None and t < self.next_due_ns - DUE_TOLERANCE_NS:
                continue    # not due: the last setpoint stands until next_due_ns
            ref = standing(self.inputs, t)
            if ref is None:
                return      # wait for the reference that stands at t
            self.next_due_ns = (t if self.next_due_ns is None else self.next_due_ns) + \
                self.period_ns
            self._step(t * 1e-9, t, self.odoms[t], ref,
                       hold_ns=self.next_due_ns - DUE_TOLERANCE_NS - t)

    def _on_timer(self):
        ns = self.get_clock().now().nanoseconds
        if self._timer_due(ns):
            self._step(ns * 1e-9, ns, self.state, self._reference_at(ns))

    def _reference_at(self, t_ns):
        """Real time: the latest reference carried to ``t_ns`` along its derivatives (at most
        its hold, one reference period, either way): the reference and the odometry come from
        two clocks, and the latest sample's age would otherwise wander through a period and
        jump back, a jitter of speed x period in the position the loop sees. Never further than
        ``reference_timeout_s``: a reference stamped far in the past or the future with a long
        ``time_from_start`` was carried by the whole difference (1000 s at 0.2 m/s: 200 m, the
        loop at its tilt limit), although a reference that old is stale by definition."""
        if self.ref is None:
            return None
        reach = min(self.ref_hold_ns, int(self.cfg.reference_timeout_s * 1e9))
        dt_ns = min(max(t_ns - self.ref_ns, -reach), reach)
        return self.ref.advanced(dt_ns * 1e-9) if dt_ns else self.ref

    def _predicted(self, stamp_ns, state, ref):
        """Prediction on: (state, reference) carried from the state's odometry stamp to the
        moment the setpoint takes effect, and the setpoint's issue time [s] (node time;
        lockstep: the step's stamp ``stamp_ns``). Off: as given, and no issue time (None)."""
        pred = self.predictor
        pred.lag_s, pred.max_horizon_s = self.cfg.predict_lag_s, self.cfg.predict_max_s
        if pred.lag_s <= 0.0:
            return state, ref, None
        now_s = (stamp_ns if self.lockstep else self.get_clock().now().nanoseconds) * 1e-9
        t_meas = (stamp_ns if self.lockstep else self.state_ns) * 1e-9
        t_to = pred.horizon(t_meas, now_s + pred.lag_s)
        p, v = pred.predict(t_meas, state.position, state.velocity, t_to)
        moved = State(p, v, state.quaternion, state.angular_velocity)
        return moved, ref.advanced(t_to - stamp_ns * 1e-9), now_s      # ref stands at stamp_ns

    # ----- loop ------------------------------------------------------------------------------
    def _update_mode(self):
        now = self._now()
        if not self.odom_wd.fresh(now):
            blind = self.mode.mode in (M.BLIND_HOLD, M.BLIND_LAND)
            land = blind and (self.mode.mode == M.BLIND_LAND or
                              self.mode.duration(now) >= self.cfg.hold_time_s)
            self.mode.stale(M.BLIND_LAND if land else M.BLIND_HOLD, now, self.odom_wd, 'odometry')
        elif not self.input_wd.fresh(now):
            if self.mode.mode != M.HOLD:
                src = self.ref if self.ref is not None else \
                    Reference(self.state.position, yaw=self.yaw)
                self.hold_ref = Reference(src.position, yaw=src.yaw)
            self.mode.stale(M.HOLD, now, self.input_wd, 'reference')
        else:
            self.mode.set(M.NOMINAL, now)
        return self.mode.mode

    def _step(self, t, stamp_ns, state, ref, hold_ns=None):
        if self.state is None or self.input_wd.last is None:
            # not started: no odometry yet, or no reference yet (a trajectory started on
            # request: before it the loop must not command, nor adapt to, a vehicle that
            # something else flies, e.g. an autopilot's own take-off)
            return
        mode = self._update_mode()
        info = None
        if mode in (M.NOMINAL, M.HOLD):
            ref = ref if mode == M.NOMINAL else self.hold_ref
            state, ref, issued = self._predicted(stamp_ns, state, ref)
            sp, info = self.ctrl.update(t, state, ref, adapt=bool(self.cfg.adapt))
            if issued is not None and C.finite(info.u_p, info.fhat):
                self.predictor.record(issued, info.u_p + info.fhat)
            self.rate.tick(t)
        else:
            self.predictor.reset()
            factor = 1.0 if mode == M.BLIND_HOLD else self.cfg.land_thrust_factor
            sp = level_setpoint(self.yaw, factor * self.hover)
        if not sp.valid or not C.finite(sp.thrust, sp.quaternion, sp.body_rate, sp.body_accel):
            self.invalid += 1
            sp, info = level_setpoint(self.yaw, self.hover), None
        self.sp = sp
        msg = C.setpoint_cdr(sp, stamp_ns, self.period_ns if hold_ns is None else hold_ns)
        self.pub.publish(msg)
        if self.lockstep:
            self._answer(stamp_ns, msg)
        self.side.publish(info, stamp_ns)


def main(args=None):
    """Entry point ``ros2 run quad_fntsmc position_controller``."""
    raise SystemExit(run(PositionControllerNode, args))


if __name__ == '__main__':
    main()
