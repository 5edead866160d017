"""Fixed-step closed-loop simulation: one vehicle or a batch, same compiled code.

Physics: RK4 at ``physics_rate_hz`` (default 1 kHz) on the full model of :mod:`.dynamics`.
Control: the attitude half runs every ``physics_rate/control_rate`` physics steps, the position
half every ``control_rate/position_rate`` attitude steps, both on the (optionally noisy)
measurement of the state at that instant; the rotor-speed command from the mixer is held until
the next control step (zero-order hold).

Figures (``METRIC_KEYS``), all over ``t >= metric_start`` (5 s by default, after the initial
transient), accumulated online inside the kernel so that a batch of 1000 vehicles needs no
per-step logs: position RMSE (3-D error norm), max position error, attitude RMSE (rotation angle
between the true attitude and the position loop's desired attitude), total variation
per second of thrust and of torque (the chattering measure; torque TV sums the three axes),
fraction of control steps where the plant's mixer saturated, and divergence (non-finite state,
invalid controller output, or position error above ``DIVERGE_M``).
"""

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from quad_fntsmc.core import dynamics, layout as L
from quad_fntsmc.core.controllers import (KERNEL_KIND, attitude_step_of, make_controller,
                                          position_step_of)
from quad_fntsmc.core.disturbance import Disturbance
from quad_fntsmc.core.mathutil import JIT, gauss
from quad_fntsmc.core.types import State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError

DIVERGE_M = 20.0
"""A position error above this [m] counts as divergence (the run of that vehicle stops)."""

# online accumulator layout
A_SSE_POS, A_MAX_POS, A_SSE_ATT, A_TV_T, A_TV_TAU, A_N_SAT, A_N, A_DIVERGED = range(8)
A_PREV_T, A_PREV_TAU, A_HAS_PREV, A_T_END, A_N_INVALID = 8, slice(9, 12), 12, 13, 14
ACC_SIZE = 15

# per-control-step log layout (single-vehicle runs)
G_T, G_POS, G_REF, G_VEL, G_Q, G_QD = 0, slice(1, 4), slice(4, 7), slice(7, 10), slice(10, 14), \
    slice(14, 18)
G_THRUST, G_TORQUE, G_SAT_MIX, G_SAT_CTRL, G_UP, G_FHAT_P, G_FHAT_A = 18, slice(19, 22), 22, 23, \
    slice(24, 27), slice(27, 30), slice(30, 33)
G_WNORM_P, G_WNORM_A, G_ATT_ERR, G_VALID = 33, 34, 35, 36
LOG_SIZE = 37

METRIC_KEYS = ('rmse_position_m', 'max_position_error_m', 'rmse_attitude_rad',
               'thrust_tv_n_per_s', 'torque_tv_nm_per_s', 'saturated_fraction', 'diverged')


@dataclass(frozen=True)
class SensorNoise:
    """White Gaussian noise on the state the controller sees (standard deviations).

    Attributes:
        position: [m]; velocity: [m/s]; attitude: [rad] (small rotation about each body axis);
        angular_velocity: [rad/s].
    """

    position: float = 0.0
    velocity: float = 0.0
    attitude: float = 0.0
    angular_velocity: float = 0.0

    def __post_init__(self):
        """Validate: finite and non-negative."""
        for name in ('position', 'velocity', 'attitude', 'angular_velocity'):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0.0:
                msg = f'SensorNoise.{name}: {v!r} must be finite and >= 0'
                raise ConfigError(msg)
            object.__setattr__(self, name, v)

    def as_array(self):
        """(4,) array: position, velocity, attitude, angular-velocity std."""
        return np.array([self.position, self.velocity, self.attitude, self.angular_velocity])


# ---------------------------------------------------------------------------------------------
@numba.njit(**JIT)
def measure(x, noise, seed, index, meas):
    """Write the measurement of state x into meas (noise from (seed, index) only)."""
    for i in range(13):
        meas[i] = x[i]
    meas[L.ADAPT] = 1.0
    if noise[0] > 0.0 or noise[1] > 0.0 or noise[2] > 0.0 or noise[3] > 0.0:
        for i in range(3):
            meas[i] += noise[0] * gauss(seed, i, index)
            meas[3 + i] += noise[1] * gauss(seed, 3 + i, index)
            meas[10 + i] += noise[3] * gauss(seed, 10 + i, index)
        # attitude: q <- q * exp(delta/2), delta ~ N(0, sigma^2 I) in the body frame
        dx = 0.5 * noise[2] * gauss(seed, 6, index)
        dy = 0.5 * noise[2] * gauss(seed, 7, index)
        dz = 0.5 * noise[2] * gauss(seed, 8, index)
        qx, qy, qz, qw = x[6], x[7], x[8], x[9]
        nx = qw * dx + qx + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz
        nw = qw - qx * dx - qy * dy - qz * dz
        n = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
        meas[6], meas[7], meas[8], meas[9] = nx / n, ny / n, nz / n, nw / n


@numba.njit(**JIT)
def _attitude_error(q, qd):
    """Rotation angle [rad] between unit quaternions q and qd."""
    d = abs(q[0] * qd[0] + q[1] * qd[1] + q[2] * qd[2] + q[3] * qd[3])
    nq = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    nd = math.sqrt(qd[0] ** 2 + qd[1] ** 2 + qd[2] ** 2 + qd[3] ** 2)
    d = d / (nq * nd) if nq * nd > 0.0 else 1.0
    return 2.0 * math.acos(min(d, 1.0))


@numba.njit(**JIT)
def simulate_one(kind, x, veh, dist, noise, seed, pos_params, pos_mem, att_params, att_mem,
                 ref_table, dt_phys, ctrl_every, pos_every, metric_start, acc, log):
    """Fly one vehicle through the whole reference table; state ``x`` is advanced in place.

    ``ref_table`` holds one reference sample per control step; ``log`` has one row per control
    step (or zero rows: no logging). ``acc`` receives the online figures (layout ``A_*``).
    """
    n_ctrl = ref_table.shape[0]
    meas = np.zeros(L.MEAS_SIZE)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    out = np.zeros(L.OUT_SIZE)
    omega = np.zeros(4)
    work = np.empty(dynamics.WORK_SIZE)
    dt_ctrl = dt_phys * ctrl_every
    dt_pos = dt_ctrl * pos_every
    do_log = log.shape[0] > 0
    for k in range(n_ctrl):
        t = k * dt_ctrl
        ref = ref_table[k]
        measure(x, noise, seed, k, meas)
        if k % pos_every == 0:
            position_step_of(kind, dt_pos, meas, ref, pos_params, pos_mem, attsp, pinfo)
        attitude_step_of(kind, dt_ctrl, meas, attsp, att_params, att_mem, out)
        thrust = out[L.O_THRUST]
        sat_mix = dynamics.mix(veh, thrust, out[L.O_TORQUE], omega)
        # figures
        ex = x[0] - ref[0]
        ey = x[1] - ref[1]
        ez = x[2] - ref[2]
        err = math.sqrt(ex * ex + ey * ey + ez * ez)
        att_err = _attitude_error(x[L.Q], attsp[L.SP_Q])
        valid = out[L.O_VALID] > 0.5
        if not valid:
            acc[A_N_INVALID] += 1.0
        if t >= metric_start - 1e-12:
            acc[A_SSE_POS] += err * err
            acc[A_MAX_POS] = max(acc[A_MAX_POS], err)
            acc[A_SSE_ATT] += att_err * att_err
            acc[A_N] += 1.0
            if sat_mix != 0:
                acc[A_N_SAT] += 1.0
            if acc[A_HAS_PREV] > 0.0:
                acc[A_TV_T] += abs(thrust - acc[A_PREV_T])
                for j in range(3):
                    acc[A_TV_TAU] += abs(out[1 + j] - acc[9 + j])
            acc[A_PREV_T] = thrust
            for j in range(3):
                acc[9 + j] = out[1 + j]
            acc[A_HAS_PREV] = 1.0
        if do_log:
            row = log[k]
            row[G_T] = t
            for j in range(3):
                row[1 + j] = x[j]
                row[4 + j] = ref[j]
                row[7 + j] = x[3 + j]
                row[19 + j] = out[1 + j]
                row[24 + j] = pinfo[j]
                row[27 + j] = pinfo[3 + j]
                row[30 + j] = out[9 + j]
            for j in range(4):
                row[10 + j] = x[6 + j]
                row[14 + j] = attsp[1 + j]
            row[G_THRUST] = thrust
            row[G_SAT_MIX] = sat_mix
            row[G_SAT_CTRL] = out[L.O_SAT]
            row[G_WNORM_P] = pinfo[L.PI_WNORM]
            row[G_WNORM_A] = out[L.O_WNORM]
            row[G_ATT_ERR] = att_err
            row[G_VALID] = 1.0 if valid else 0.0
        finite = True
        for i in range(L.STATE_SIZE):
            if not math.isfinite(x[i]):
                finite = False
        if not finite or not math.isfinite(err) or err > DIVERGE_M or not valid:
            acc[A_DIVERGED] = 1.0
            acc[A_T_END] = t
            return k + 1
        for s in range(ctrl_every):
            dynamics.rk4_step_work(t + s * dt_phys, dt_phys, x, veh, omega, dist, x, work)
    acc[A_T_END] = n_ctrl * dt_ctrl
    return n_ctrl


@numba.njit(parallel=True, **JIT)
def simulate_batch(kind, x, veh, dist, noise, seeds, pos_params, pos_mem, att_params, att_mem,
                   ref_table, dt_phys, ctrl_every, pos_every, metric_start, acc):
    """``simulate_one`` for every row (vehicle) of the 2-D arrays, in parallel; no logs."""
    n = x.shape[0]
    empty = np.zeros((0, LOG_SIZE))
    for b in numba.prange(n):
        simulate_one(kind, x[b], veh[b], dist[b], noise[b], seeds[b], pos_params[b], pos_mem[b],
                     att_params[b], att_mem[b], ref_table, dt_phys, ctrl_every, pos_every,
                     metric_start, acc[b], empty)


def figures_from_acc(acc, dt_ctrl):
    """The METRIC_KEYS figures from one accumulator row (``dt_ctrl``: control period [s])."""
    n = max(acc[A_N], 1.0)
    span = max((acc[A_N] - 1.0), 1.0)
    diverged = bool(acc[A_DIVERGED] > 0.5)
    return {
        'rmse_position_m': float(math.sqrt(acc[A_SSE_POS] / n)),
        'max_position_error_m': float(acc[A_MAX_POS]),
        'rmse_attitude_rad': float(math.sqrt(acc[A_SSE_ATT] / n)),
        'thrust_tv_n_per_s': float(acc[A_TV_T] / (span * dt_ctrl)),
        'torque_tv_nm_per_s': float(acc[A_TV_TAU] / (span * dt_ctrl)),
        'saturated_fraction': float(acc[A_N_SAT] / n),
        'diverged': diverged,
    }


def compute_metrics(t, position, position_ref, attitude_error, thrust, torque, saturated,
                    metric_start=5.0, diverged=False):
    """The same figures as the simulator's, from logged arrays (e.g. recorded from topics).

    Args:
        t: (n,) sample times [s], uniformly spaced; position, position_ref: (n, 3) [m];
        attitude_error: (n,) rotation angle [rad] between attitude and desired attitude (or
        None); thrust: (n,) [N]; torque: (n, 3) [N m]; saturated: (n,) bool (or None).
    """
    t = np.asarray(t, dtype=float)
    sel = t >= metric_start - 1e-12
    err = np.linalg.norm(np.asarray(position)[sel] - np.asarray(position_ref)[sel], axis=1)
    n = max(int(sel.sum()), 1)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    thr = np.asarray(thrust, dtype=float)[sel]
    tau = np.asarray(torque, dtype=float)[sel]
    span = max(n - 1, 1) * dt
    att = np.zeros(n) if attitude_error is None else np.asarray(attitude_error)[sel]
    sat = np.zeros(n) if saturated is None else np.asarray(saturated, dtype=float)[sel]
    return {
        'rmse_position_m': float(np.sqrt(np.mean(err ** 2))) if err.size else float('nan'),
        'max_position_error_m': float(err.max()) if err.size else float('nan'),
        'rmse_attitude_rad': float(np.sqrt(np.mean(att ** 2))) if att.size else 0.0,
        'thrust_tv_n_per_s': float(np.abs(np.diff(thr)).sum() / span),
        'torque_tv_nm_per_s': float(np.abs(np.diff(tau, axis=0)).sum() / span),
        'saturated_fraction': float(np.mean(sat != 0)) if sat.size else 0.0,
        'diverged': bool(diverged),
    }


# ---------------------------------------------------------------------------------------------
def initial_state_array(state, vehicle):
    """Plant state array from a State, rotors spinning at the vehicle's hover speed."""
    x = np.zeros(L.STATE_SIZE)
    x[:13] = State.to_meas(state)[:13]
    x[L.ROTOR] = math.sqrt(vehicle.hover_thrust / 4.0 / vehicle.k_f)
    return x


def control_decimation(physics_rate_hz, control_rate_hz, position_rate_hz):
    """(physics steps per control step, control steps per position step).

    Raises ConfigError unless both ratios are whole numbers >= 1.
    """
    ctrl_every = physics_rate_hz / control_rate_hz
    pos_every = control_rate_hz / position_rate_hz
    for name, v in (('physics_rate_hz / control_rate_hz', ctrl_every),
                    ('control_rate_hz / position_rate_hz', pos_every)):
        if v < 1.0 - 1e-9 or abs(v - round(v)) > 1e-6:
            msg = f'{name} = {v:g} must be a whole number >= 1'
            raise ConfigError(msg)
    return int(round(ctrl_every)), int(round(pos_every))


@dataclass
class SimResult:
    """Outcome of one simulated flight.

    Attributes:
        metrics: the figures (``METRIC_KEYS`` plus scenario, controller, sim_time_s, wall_time_s).
        log: per-control-step arrays (``t``, ``position``, ``position_ref``, ``velocity``,
            ``quaternion``, ``quaternion_d``, ``thrust``, ``torque``, ``saturated``, ``u_p``,
            ``fhat_position``, ``fhat_attitude``, ``disturbance_position`` (true lumped position
            term: measured acceleration minus u_p), ``weight_norm_position``, ...).
    """

    metrics: dict
    log: dict = field(default_factory=dict)


def _log_dict(log, n, dt_ctrl):
    log = log[:n]
    vel = log[:, G_VEL]
    acc = np.vstack([np.diff(vel, axis=0) / dt_ctrl, np.full((1, 3), np.nan)]) if n > 1 else \
        np.full((n, 3), np.nan)
    return {
        't': log[:, G_T], 'position': log[:, G_POS], 'position_ref': log[:, G_REF],
        'velocity': vel, 'quaternion': log[:, G_Q], 'quaternion_d': log[:, G_QD],
        'thrust': log[:, G_THRUST], 'torque': log[:, G_TORQUE],
        'saturated': log[:, G_SAT_MIX] != 0, 'controller_saturated': log[:, G_SAT_CTRL] > 0.5,
        'u_p': log[:, G_UP], 'fhat_position': log[:, G_FHAT_P],
        'fhat_attitude': log[:, G_FHAT_A], 'disturbance_position': acc - log[:, G_UP],
        'weight_norm_position': log[:, G_WNORM_P], 'weight_norm_attitude': log[:, G_WNORM_A],
        'attitude_error': log[:, G_ATT_ERR], 'valid': log[:, G_VALID] > 0.5,
    }


def run(scenario, controller='fntsmc_rbfnn', gains=None, log=True, seed=None):
    """Fly ``scenario`` (a :class:`~.scenarios.Scenario`) with ``controller``; return SimResult."""
    ctrl_every, pos_every = control_decimation(
        scenario.physics_rate_hz, scenario.control_rate_hz, scenario.position_rate_hz)
    ctrl = make_controller(controller, scenario.controller_vehicle, gains,
                           scenario.control_rate_hz, scenario.position_rate_hz)
    dt_phys = 1.0 / scenario.physics_rate_hz
    dt_ctrl = dt_phys * ctrl_every
    n_ctrl = int(round(scenario.duration / dt_ctrl))
    ref_table = np.ascontiguousarray(scenario.trajectory.sample(np.arange(n_ctrl) * dt_ctrl))
    x = initial_state_array(scenario.initial_state, scenario.vehicle)
    acc = np.zeros(ACC_SIZE)
    logbuf = np.zeros((n_ctrl if log else 0, LOG_SIZE))
    seed = scenario.seed if seed is None else seed
    wall = time.perf_counter()
    n = simulate_one(KERNEL_KIND[controller], x, scenario.vehicle.as_array(),
                     scenario.disturbance.as_array(), scenario.noise.as_array(),
                     seed, ctrl.position.params, ctrl.position.mem, ctrl.attitude.params,
                     ctrl.attitude.mem, ref_table, dt_phys, ctrl_every, pos_every,
                     scenario.metric_start, acc, logbuf)
    wall = time.perf_counter() - wall
    metrics = {'scenario': scenario.name, 'controller': controller}
    metrics.update(figures_from_acc(acc, dt_ctrl))
    metrics['sim_time_s'] = float(acc[A_T_END])
    metrics['wall_time_s'] = wall
    return SimResult(metrics, _log_dict(logbuf, n, dt_ctrl) if log else {})


# ---------------------------------------------------------------------------------------------
@numba.njit(**JIT)
def _advance(x, veh, omega, dist, t, dt, n, work):
    for s in range(n):
        dynamics.rk4_step_work(t + s * dt, dt, x, veh, omega, dist, x, work)


class Plant:
    """The simulated vehicle as a stepping object (what the ``plant`` node integrates).

    ``step(thrust, torque, duration)`` mixes the wrench into rotor-speed commands (true vehicle,
    per-rotor limits) and integrates ``duration`` seconds at ``physics_rate_hz``;
    ``measure()`` returns the noisy state the controllers see (noise index = number of
    ``step`` calls, as in :func:`run`, so a lockstep graph sees the same noise). ``step`` is
    :meth:`mix` + :meth:`advance` + :meth:`end_step`; an inner loop that mixes at its own ticks
    within one step (:class:`~quad_fntsmc.core.autopilot.InnerLoopPlant`) calls those parts.
    """

    def __init__(self, vehicle=None, disturbance=None, noise=None, seed=0,
                 physics_rate_hz=1000.0, initial_state=None):
        self.vehicle = vehicle if vehicle is not None else VehicleParams()
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.noise = noise if noise is not None else SensorNoise()
        if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0):
            msg = f'physics_rate_hz: {physics_rate_hz!r} must be a positive number [Hz]'
            raise ConfigError(msg)
        self.dt = 1.0 / physics_rate_hz
        self.seed = int(seed)
        self._veh = self.vehicle.as_array()
        self._dist = self.disturbance.as_array()
        self._noise = self.noise.as_array()
        self._omega = np.zeros(4)
        self._work = np.zeros(dynamics.WORK_SIZE)
        self._meas = np.zeros(L.MEAS_SIZE)
        self.reset(initial_state)

    def reset(self, state=None):
        """Put the vehicle at ``state`` (default: at rest at the origin), rotors at hover."""
        self.x = initial_state_array(state if state is not None else State(), self.vehicle)
        self._omega[:] = self.x[L.ROTOR]
        self.physics_steps = 0
        self.t = 0.0
        self.steps = 0
        self.saturated = False

    def physics_count(self, duration):
        """Physics steps [-] that one ``step(..., duration)`` call integrates (at least 1)."""
        return max(int(round(duration / self.dt)), 1)

    def step(self, thrust, torque, duration):
        """Apply thrust [N] and torque [N m] (body FLU) for ``duration`` [s]; returns sat bits."""
        thrust = float(thrust)
        torque = np.asarray(torque, dtype=np.float64)
        if not math.isfinite(thrust + sum(torque.tolist())):    # any NaN / inf (one float sum)
            msg = 'Plant.step: thrust and torque must be finite'
            raise ConfigError(msg)
        n = self.physics_count(duration)
        sat = self.mix(thrust, torque)
        self.advance(n)
        self.end_step(sat)
        return sat

    # lower level: what step() is made of (an inner loop mixes several times within one step)
    def mix(self, thrust, torque):
        """Mix thrust [N] and torque (3,) [N m] (body FLU, finite) into the rotor-speed commands
        held by :meth:`advance`; returns the mixer's sat bits (``dynamics.MIX_*``)."""
        return dynamics.mix(self._veh, thrust, torque, self._omega)

    def advance(self, n):
        """Integrate ``n`` physics steps with the held rotor commands (``t`` advances; it is
        not a step call: ``steps`` and the noise index do not)."""
        _advance(self.x, self._veh, self._omega, self._dist, self.t, self.dt, n, self._work)
        self.physics_steps += n
        self.t = self.physics_steps * self.dt     # k * dt, as in simulate_one (no drift)

    def end_step(self, sat):
        """Count one step call (the noise index of :meth:`measure`) and record its sat bits."""
        self.steps += 1
        self.saturated = sat != 0

    @property
    def state(self):
        """The true state (State)."""
        return State.from_array(self.x)

    def measure(self):
        """The measured (noisy) state (State)."""
        return State.from_array(self.measure_array())

    def measure_array(self):
        """The measured state as the kernel array (``layout.P``, ``V``, ``Q``, ``W``; a buffer
        reused by the next call)."""
        measure(self.x, self._noise, self.seed, self.steps, self._meas)
        return self._meas


def _per_run(value, n, name):
    """Broadcast a single value (or a list of n values) to a list of n values."""
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            msg = f'run_batch: {name} has {len(value)} entries for {n} runs'
            raise ConfigError(msg)
        return list(value)
    return [value] * n


def run_batch(scenario, controller='fntsmc_rbfnn', n=None, vehicles=None,
              controller_vehicles=None, disturbances=None, seeds=None, gains=None):
    """Fly ``n`` copies of ``scenario`` at once, each with its own parameters; figures only.

    Each of ``vehicles`` (true plant), ``controller_vehicles`` (nominal model), ``disturbances``,
    ``seeds`` and ``gains`` is one value for every run or a list with one entry per run (default:
    the scenario's). Runs use the same compiled per-vehicle kernel as :func:`run` in parallel
    threads, so row i equals ``run`` of the same settings to rounding (tested to 1e-9).

    Returns:
        (metrics, wall_time_s): a list of n figure dicts (``METRIC_KEYS`` + ``sim_time_s``) and
        the wall-clock time of the batched integration.
    """
    if n is None:
        n = next((len(v) for v in (vehicles, controller_vehicles, disturbances, seeds, gains)
                  if isinstance(v, (list, tuple))), 1)
    veh = _per_run(vehicles if vehicles is not None else scenario.vehicle, n, 'vehicles')
    cveh = _per_run(controller_vehicles if controller_vehicles is not None
                    else scenario.controller_vehicle, n, 'controller_vehicles')
    dist = _per_run(disturbances if disturbances is not None else scenario.disturbance, n,
                    'disturbances')
    seed = _per_run(seeds if seeds is not None else scenario.seed, n, 'seeds')
    gain = _per_run(gains, n, 'gains')
    ctrl_every, pos_every = control_decimation(
        scenario.physics_rate_hz, scenario.control_rate_hz, scenario.position_rate_hz)
    dt_phys = 1.0 / scenario.physics_rate_hz
    dt_ctrl = dt_phys * ctrl_every
    n_ctrl = int(round(scenario.duration / dt_ctrl))
    ref_table = np.ascontiguousarray(scenario.trajectory.sample(np.arange(n_ctrl) * dt_ctrl))
    ctrls = [make_controller(controller, cveh[i], gain[i], scenario.control_rate_hz,
                             scenario.position_rate_hz) for i in range(n)]
    x = np.stack([initial_state_array(scenario.initial_state, v) for v in veh])
    acc = np.zeros((n, ACC_SIZE))
    wall = time.perf_counter()
    simulate_batch(KERNEL_KIND[controller], x, np.stack([v.as_array() for v in veh]),
                   np.stack([d.as_array() for d in dist]),
                   np.tile(scenario.noise.as_array(), (n, 1)), np.asarray(seed, dtype=np.int64),
                   np.stack([c.position.params for c in ctrls]),
                   np.stack([c.position.mem for c in ctrls]),
                   np.stack([c.attitude.params for c in ctrls]),
                   np.stack([c.attitude.mem for c in ctrls]),
                   ref_table, dt_phys, ctrl_every, pos_every, scenario.metric_start, acc)
    wall = time.perf_counter() - wall
    out = []
    for i in range(n):
        m = figures_from_acc(acc[i], dt_ctrl)
        m['sim_time_s'] = float(acc[i, A_T_END])
        out.append(m)
    return out, wall
