"""Gain tuning with the batched simulator: robust cost, constrained search space, ROS 2 YAML out.

Search space (:func:`parameter_space`): a chosen subset of one controller's gains, each tuned
value shared by several axes (e.g. position beta for x, y and z; attitude k1 for roll and pitch,
yaw keeps its value). Each parameter lives in a transformed coordinate ``z`` that maps onto the
gain's allowed interval (its :class:`~quad_fntsmc.core.gains.GainSpec`):

- positive gains with no practical upper bound, or a small value in a wide ``(0, hi]`` range
  (sigma): ``x = exp(z)`` (log scale), ``z`` in ``log(x0) +- log(SPAN)``, kept below ``hi``;
- bounded gains (alpha in (0.5, 1), rho in (0, 1)): ``x = lo + (hi - lo) / (1 + exp(-z))``,
  ``z`` in ``logit(x0) +- LOGIT_SPAN`` and never beyond +-8, so open ends are never reached.

Every candidate is then validated as a whole with ``validate_controller_gains`` (ranges and the
cross-constraints such as the cascade ratio); an invalid candidate costs :data:`INVALID_COST`
and is never flown.

Cost (:class:`TuningProblem`): the runs are several scenarios x a few sampled vehicles / winds /
seeds (:func:`..montecarlo.sample_runs`), the same for every candidate. Per scenario: p95 of the
position RMSE over its runs (a diverged run counts as ``sim.DIVERGE_M``) + ``chatter_weight`` x
the median normalised chattering (thrust TV / nominal hover thrust + torque TV / sum of the
nominal torque limits, both [1/s]); the cost is the mean over scenarios +
``FAIL_WEIGHT`` x the failure fraction over all runs (failed = diverged or RMSE above
``fail_rmse``). Units: metres.

Optimiser: ``scipy.optimize.differential_evolution`` (``vectorized``: one generation = one
batched simulation of every candidate x every run), population seeded with the starting gains
and a Latin hypercube, no polishing, ``budget`` = total number of cost evaluations (candidates).
DE is elitist, so the result is never worse than the starting gains on the tuning runs.

Output (:func:`write_tuned_yaml`): a ROS 2 params file with ``/**/position_controller`` and
``/**/attitude_controller`` sections, parameters ``<group>.<gain>`` (the names the nodes declare,
``nodes/params.py``) plus ``controller`` and, when the tuning vehicle is given, ``vehicle.*``
(the controllers' nominal model). :func:`load_tuned` reads it back for the core:
``make_controller(name, vehicle, gains=load_tuned(path))``.
"""

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from quad_fntsmc.core import sim
from quad_fntsmc.core.config import load_yaml
from quad_fntsmc.core.controllers import (HALVES, groups, load_default_gains,
                                          validate_controller_gains)
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.evaluation import montecarlo as mc

SPAN = 5.0
"""Log-scale search box: from x0 / SPAN to x0 * SPAN."""
LOGIT_SPAN = 3.0
"""Logistic search box: logit(x0) +- LOGIT_SPAN (clipped to +-8)."""
INVALID_COST = 1e3
"""Cost of a candidate that fails validation (never flown)."""
FAIL_WEIGHT = 10.0
"""Cost [m] per unit failure fraction."""
CHATTER_WEIGHT = 0.02
"""Cost [m] per unit normalised chattering [1/s]."""
DEFAULT_SCENARIOS = ('figure8_wind', 'helix_disturbed', 'step')
NODE_SECTIONS = {'position': 'position_controller', 'attitude': 'attitude_controller'}

# (half, group, gain, axes) of the default search space of each controller family
_FNTSMC_SPACE = (
    ('position', 'fntsmc', 'beta', (0, 1, 2)),
    ('position', 'fntsmc', 'k1', (0, 1, 2)),
    ('position', 'fntsmc', 'k2', (0, 1, 2)),
    ('position', 'fntsmc', 'alpha', (0, 1, 2)),
    ('position', 'fntsmc', 'sigma', (0, 1, 2)),
    ('position', 'rbfnn', 'gamma', (0, 1, 2)),
    ('attitude', 'fntsmc', 'beta', (0, 1)),
    ('attitude', 'fntsmc', 'k1', (0, 1)),
    ('attitude', 'fntsmc', 'k2', (0, 1)),
    ('attitude', 'fntsmc', 'alpha', (0, 1)),
    ('attitude', 'fntsmc', 'sigma', (0, 1)),
    ('attitude', 'rbfnn', 'gamma', (0, 1)),
)


@dataclass(frozen=True)
class Parameter:
    """One tuned coordinate: gain ``half.group.gain`` at ``axes`` (all equal), scale 'log' or
    'logit'; ``z_low``, ``z_high``: the search box in the transformed coordinate."""

    half: str
    group: str
    gain: str
    axes: tuple
    scale: str
    low: float
    high: float
    z_low: float
    z_high: float
    z0: float

    @property
    def name(self):
        """``half.group.gain[axes]``."""
        return f'{self.half}.{self.group}.{self.gain}[{",".join(map(str, self.axes))}]'

    def to_value(self, z):
        """Transformed coordinate (clipped to the box) -> gain value inside the interval."""
        z = min(max(float(z), self.z_low), self.z_high)
        if self.scale == 'log':
            return float(math.exp(z))
        return float(self.low + (self.high - self.low) / (1.0 + math.exp(-z)))


def _spec(controller, half, group, gain):
    grp = groups(controller, half).get(group)
    spec = next((s for s in grp.specs if s.name == gain), None) if grp else None
    if spec is None:
        msg = f'{controller}: no gain {half}.{group}.{gain}'
        raise ConfigError(msg)
    return spec


def make_parameter(controller, half, group, gain, axes, x0):
    """The Parameter for one gain (scale and box chosen from its GainSpec and start value)."""
    spec = _spec(controller, half, group, gain)
    if spec.integer:
        msg = f'{half}.{group}.{gain} is an integer gain; not tunable here'
        raise ConfigError(msg)
    x0 = float(x0)
    lo, hi = spec.low, spec.high
    if not (lo <= x0 <= hi):
        msg = f'{half}.{group}.{gain}: start value {x0:g} outside {spec.interval()}'
        raise ConfigError(msg)
    if lo >= 0.0 and x0 > 0.0 and (hi >= 1e5 or (lo == 0.0 and x0 < 0.1 * hi)):
        z0 = math.log(x0)
        # stay strictly inside (lo, hi) when an end is open, inside [lo, hi] otherwise
        z_hi = min(z0 + math.log(SPAN), math.log(hi) - 1e-9)
        z_lo = max(z0 - math.log(SPAN), math.log(lo) + 1e-9 if lo > 0 else -700.0)
        return Parameter(half, group, gain, tuple(axes), 'log', lo, hi, z_lo, z_hi, z0)
    frac = (x0 - lo) / (hi - lo)
    frac = min(max(frac, 1e-3), 1.0 - 1e-3)
    z0 = math.log(frac / (1.0 - frac))
    return Parameter(half, group, gain, tuple(axes), 'logit', lo, hi,
                     max(z0 - LOGIT_SPAN, -8.0), min(z0 + LOGIT_SPAN, 8.0), z0)


def parameter_space(controller, start_gains=None, space=None):
    """The default search space of ``controller`` around ``start_gains`` (validated complete
    gains; defaults if None): list of Parameter.

    fntsmc family: per loop beta, k1, k2, alpha, sigma, Gamma (Gamma only with the network),
    position values shared by x, y, z, attitude values by roll and pitch (yaw kept). pid / se3:
    every non-integer, positive gain outside ``limits`` (and not at an end of a bounded range),
    shared across each vector's axes.
    """
    start = start_gains or validate_controller_gains(controller)
    if space is None:
        if controller in ('fntsmc_rbfnn', 'fntsmc'):
            space = [s for s in _FNTSMC_SPACE
                     if not (s[1] == 'rbfnn' and start[s[0]]['rbfnn']['enabled'] < 0.5)]
        else:
            space = []
            for half in HALVES:
                for gname, grp in groups(controller, half).items():
                    if gname == 'limits':
                        continue
                    for spec in grp.specs:
                        v = np.atleast_1d(start[half][gname][spec.name])
                        if spec.integer or not np.all(v > 0):
                            continue
                        if spec.high < 1e5 and (v[0] >= spec.high or v[0] <= spec.low):
                            continue            # at an end of its range on purpose (e.g. 1.0)
                        space.append((half, gname, spec.name, tuple(range(spec.size))))
    out = []
    for half, group, gain, axes in space:
        v = np.atleast_1d(np.asarray(start[half][group][gain], dtype=float))
        out.append(make_parameter(controller, half, group, gain, axes, v[axes[0]]))
    return out


def gains_from_z(params, z, start_gains):
    """Nested gains mapping: ``start_gains`` with every parameter set from coordinate vector z."""
    g = {h: {grp: dict(vals) for grp, vals in start_gains[h].items()} for h in HALVES}
    for p, zi in zip(params, z):
        cur = g[p.half][p.group][p.gain]
        value = p.to_value(float(zi))
        if isinstance(cur, np.ndarray) or isinstance(cur, (list, tuple)):
            arr = np.array(cur, dtype=float)
            arr[list(p.axes)] = value
            g[p.half][p.group][p.gain] = arr
        else:
            g[p.half][p.group][p.gain] = value
    return g


# ---------------------------------------------------------------------------------------------
def cost_from_metrics(per_scenario, scenarios, fail_rmse=mc.FAIL_RMSE_M,
                      chatter_weight=CHATTER_WEIGHT):
    """Cost [m] and its parts from ``per_scenario``: list (one per scenario) of lists of figures.

    Returns ``(cost, parts)`` with parts: p95 per scenario, chattering per scenario, failure
    fraction.
    """
    parts = {'p95_rmse_m': [], 'chatter_per_s': [], 'failures': 0, 'runs': 0}
    total = 0.0
    for sc, metrics in zip(scenarios, per_scenario):
        nom = sc.controller_vehicle
        hover, tau = nom.hover_thrust, float(np.sum(nom.torque_max()))
        rmse = np.array([sim.DIVERGE_M if m['diverged'] or not math.isfinite(m['rmse_position_m'])
                         else m['rmse_position_m'] for m in metrics])
        chat = np.array([m['thrust_tv_n_per_s'] / hover + m['torque_tv_nm_per_s'] / tau
                         for m in metrics])
        chat = np.where(np.isfinite(chat), chat, 1e3)
        fail = np.array([m['diverged'] for m in metrics]) | (rmse > fail_rmse)
        p95 = float(np.percentile(rmse, 95))
        ch = float(np.median(chat))
        parts['p95_rmse_m'].append(p95)
        parts['chatter_per_s'].append(ch)
        parts['failures'] += int(fail.sum())
        parts['runs'] += len(metrics)
        total += p95 + chatter_weight * ch
    frac = parts['failures'] / max(parts['runs'], 1)
    parts['failure_fraction'] = frac
    return total / len(scenarios) + FAIL_WEIGHT * frac, parts


@dataclass
class TuningProblem:
    """The runs and the cost function of a tuning (or evaluation) problem.

    Attributes:
        controller: controller name; scenarios: Scenario objects (already retargeted);
        samples: one :class:`..montecarlo.Samples` per scenario (shared by every candidate);
        fail_rmse [m], chatter_weight [m s]; chunk: runs per chunk (None: the executor's
        choice); executor: where the runs fly (None: in-process; ``evaluation.executor``).
    """

    controller: str
    scenarios: list
    samples: list
    fail_rmse: float = mc.FAIL_RMSE_M
    chatter_weight: float = CHATTER_WEIGHT
    chunk: int = 400
    executor: object = None
    evaluations: int = 0
    history: list = field(default_factory=list)

    def evaluate(self, candidates):
        """Costs (list) of a list of gain mappings (each None/partial/complete); invalid -> 
        INVALID_COST. Every candidate is recorded in ``history`` as (gains, cost, parts)."""
        valid, costs = [], [INVALID_COST] * len(candidates)
        for i, g in enumerate(candidates):
            try:
                valid.append((i, validate_controller_gains(self.controller, g)))
            except ConfigError:
                pass
        per = {i: [] for i, _ in valid}
        batches = []
        for sc, smp in zip(self.scenarios, self.samples):
            if not valid:
                break
            r = smp.runs
            gains = [g for _, g in valid for _ in range(r)]
            veh = smp.vehicles * len(valid)
            dist = smp.disturbances * len(valid)
            seeds = list(smp.noise_seed) * len(valid)
            batches.append(mc.prepare_batch(sc, self.controller, veh, dist, seeds, gains))
        if batches:      # every scenario's runs in one go (on a cluster: all chunks in flight)
            flown, _ = mc.fly_batches(batches, self.chunk, executor=self.executor)
            for smp, metrics in zip(self.samples, flown):
                r = smp.runs
                for k, (i, _) in enumerate(valid):
                    per[i].append(metrics[k * r:(k + 1) * r])
        parts_of = {}
        for i, _ in valid:
            costs[i], parts_of[i] = cost_from_metrics(per[i], self.scenarios, self.fail_rmse,
                                                      self.chatter_weight)
        vmap = dict(valid)
        for i, g in enumerate(candidates):
            self.history.append((vmap.get(i, g), costs[i], parts_of.get(i)))
        self.evaluations += len(candidates)
        return costs

    def cost(self, gains=None):
        """Cost of one gain set (and its parts)."""
        c = self.evaluate([gains])[0]
        return c, self.history[-1][2]


def make_problem(controller, scenarios=DEFAULT_SCENARIOS, vehicle=None, samples=6, seed=0,
                 mass_error=mc.DEFAULT_MASS_ERROR, inertia_error=mc.DEFAULT_INERTIA_ERROR,
                 wind=None, duration=None, fail_rmse=mc.FAIL_RMSE_M, executor=None):
    """A TuningProblem: each scenario (name or Scenario), retargeted to ``vehicle`` if given,
    with ``samples`` sampled runs (seed ``seed``); ``duration`` overrides every scenario's;
    ``executor``: where the runs fly (None: in-process; on a cluster the chunks are sized to
    its workers)."""
    scs = []
    for s in scenarios:
        sc = get_scenario(s) if isinstance(s, str) else s
        if duration is not None:
            sc = sc.with_(duration=float(duration), metric_start=min(sc.metric_start,
                                                                     0.5 * float(duration)))
        if vehicle is not None:
            sc = mc.retarget(sc, vehicle)
        scs.append(sc)
    smp = [mc.sample_runs(sc, samples, seed + 1000 * k, mass_error, inertia_error, wind)
           for k, sc in enumerate(scs)]
    chunk = 400 if executor is None or isinstance(executor, mc.InProcess) else None
    return TuningProblem(controller, scs, smp, fail_rmse, chunk=chunk, executor=executor)


@dataclass
class TuningResult:
    """Outcome of :func:`tune`: best and start gains, costs and parts, evaluations, wall time."""

    controller: str
    params: list
    best_gains: dict
    best_cost: float
    best_parts: dict
    start_gains: dict
    start_cost: float
    start_parts: dict
    evaluations: int
    wall_time_s: float
    history: list


def tune(problem, budget=200, seed=0, start_gains=None, params=None, popsize=None,
         progress=False):
    """Search the gains of ``problem.controller`` with differential evolution; see module doc.

    ``budget``: total number of cost evaluations (>= 5); ``popsize``: candidates per generation
    (default: about sqrt(budget) x 2, at least 5, at most 4 x the dimension, never above budget).
    """
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc
    budget = int(budget)
    if budget < 5:
        msg = f'budget: {budget} must be >= 5 cost evaluations'
        raise ConfigError(msg)
    start = validate_controller_gains(problem.controller, start_gains)
    params = params or parameter_space(problem.controller, start)
    dim = len(params)
    if popsize is None:
        popsize = int(min(max(5, round(2 * math.sqrt(budget))), max(5, 4 * dim)))
    popsize = int(min(max(popsize, 5), budget))
    generations = budget // popsize - 1
    lo = np.array([p.z_low for p in params])
    hi = np.array([p.z_high for p in params])
    z0 = np.array([p.z0 for p in params])
    init = qmc.scale(qmc.LatinHypercube(d=dim, seed=seed).random(popsize), lo, hi)
    init[0] = z0
    wall = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=budget, unit='eval', desc=f'tune {problem.controller}',
                   dynamic_ncols=True)
    best = {'cost': math.inf}
    n0 = len(problem.history)
    e0 = problem.evaluations

    def func(z):
        z = np.atleast_2d(np.asarray(z, dtype=float).T)    # (S, dim)
        room = budget - (problem.evaluations - e0)
        cands = [start if np.allclose(zi, z0, rtol=0.0, atol=1e-9)
                 else gains_from_z(params, zi, start)
                 for zi in z[:max(room, 0)]]
        costs = problem.evaluate(cands) if cands else []
        costs = list(costs) + [INVALID_COST] * (len(z) - len(cands))
        if bar is not None:
            bar.update(len(cands))
            best['cost'] = min([best['cost']] + costs)
            bar.set_postfix_str(f'best {best["cost"]:.4g}')
        return np.array(costs)

    try:
        if generations >= 0:
            differential_evolution(func, list(zip(lo, hi)), maxiter=max(generations, 0),
                                   popsize=popsize, init=init, polish=False, tol=0.0, atol=0.0,
                                   vectorized=True, updating='deferred', rng=seed,
                                   mutation=(0.5, 1.0), recombination=0.7)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall
    hist = problem.history[n0:]
    start_cost, start_parts = hist[0][1], hist[0][2]
    k = int(np.argmin([h[1] for h in hist]))
    return TuningResult(problem.controller, params, hist[k][0], hist[k][1], hist[k][2], start,
                        start_cost, start_parts, problem.evaluations - e0, wall, hist)


# ---------------------------------------------------------------------------------------------
def _plain(value, integer=False):
    if isinstance(value, np.ndarray):
        return [int(round(v)) if integer else float(v) for v in value]
    return int(round(value)) if integer else float(value)


def write_tuned_yaml(path, controller, gains, vehicle=None, header=''):
    """Write a ROS 2 params file (see module doc) with the complete validated ``gains``."""
    gains = validate_controller_gains(controller, gains)
    doc = {}
    for half in HALVES:
        params = {'controller': controller}
        if vehicle is not None:
            for k, v in vehicle.to_mapping().items():
                params[f'vehicle.{k}'] = [float(x) for x in v] if isinstance(v, list) else float(v)
        for gname, grp in groups(controller, half).items():
            for spec in grp.specs:
                params[f'{gname}.{spec.name}'] = _plain(gains[half][gname][spec.name],
                                                        spec.integer)
        doc[f'/**/{NODE_SECTIONS[half]}'] = {'ros__parameters': params}
    text = yaml.safe_dump(doc, default_flow_style=None, sort_keys=False, width=4096)
    lines = ''.join(f'# {ln}\n' if ln else '#\n' for ln in header.splitlines())
    Path(path).write_text(lines + text, encoding='utf-8')
    return path


def _sections(path):
    data = load_yaml(path)
    out = {}
    for key, value in data.items():
        node = str(key).rstrip('/').split('/')[-1]
        for half, name in NODE_SECTIONS.items():
            if node == name and isinstance(value, dict):
                out[half] = dict(value.get('ros__parameters') or {})
    if not out:
        msg = (f'{path}: no position_controller / attitude_controller ros__parameters '
               f'section')
        raise ConfigError(msg)
    return out


def load_tuned_file(path):
    """``(controller, gains, vehicle)`` from a params file: controller name (None if absent),
    validated complete gains, the ``vehicle.*`` nominal model (None if absent)."""
    secs = _sections(path)
    names = {s.get('controller') for s in secs.values()} - {None}
    if len(names) > 1:
        msg = f'{path}: position and attitude sections name different controllers {names}'
        raise ConfigError(msg)
    controller = names.pop() if names else None
    ctl = controller or 'fntsmc_rbfnn'
    gains, vehicle = {}, None
    for half, params in secs.items():
        known = groups(ctl, half)
        g = {}
        veh = {}
        for key, value in params.items():
            if key.startswith('vehicle.'):
                veh[key[len('vehicle.'):]] = value
                continue
            grp, _, gain = key.partition('.')
            if grp in known and gain:
                g.setdefault(grp, {})[gain] = value
        gains[half] = g
        if veh and vehicle is None:
            vehicle = VehicleParams.from_mapping(veh)
    try:
        full = validate_controller_gains(ctl, gains)
    except ConfigError as exc:
        msg = f'{path}: {exc}'
        raise ConfigError(msg) from None
    return controller, full, vehicle


def load_tuned(path, controller=None):
    """The gains of a tuned params file, for ``make_controller(name, vehicle, gains=...)``.

    ``controller``: if given, the file must be for that controller (ConfigError otherwise).
    """
    name, gains, _ = load_tuned_file(path)
    if controller is not None and name is not None and name != controller:
        msg = f'{path}: gains are for controller {name!r}, not {controller!r}'
        raise ConfigError(msg)
    return gains


def load_vehicle(path):
    """VehicleParams from a YAML mapping of its fields (top level or under ``vehicle:``)."""
    data = load_yaml(path)
    if isinstance(data.get('vehicle'), dict):
        data = data['vehicle']
    try:
        return VehicleParams.from_mapping(data)
    except ConfigError as exc:
        msg = f'{path}: {exc}'
        raise ConfigError(msg) from None


def changed_gains(start, best, params):
    """``[(parameter name, start value, tuned value)]`` of the tuned parameters."""
    out = []
    for p in params:
        a = np.atleast_1d(start[p.half][p.group][p.gain])[p.axes[0]]
        b = np.atleast_1d(best[p.half][p.group][p.gain])[p.axes[0]]
        out.append((p.name, float(a), float(b)))
    return out


def default_gains(controller):
    """The controller's validated default gains (convenience)."""
    return validate_controller_gains(controller, load_default_gains(controller))


def main_cli(args, executor=None):
    """``quad-fntsmc tune`` (argparse namespace from ``cli.build_parser``); returns exit code.
    ``executor``: where the runs fly (``evaluation.executor``; None: in-process)."""
    import json
    import sys
    vehicle = load_vehicle(args.vehicle) if args.vehicle else None
    scen = [s.strip() for s in args.scenarios.split(',') if s.strip()]
    start = load_tuned(args.start, args.controller) if args.start else None
    problem = make_problem(args.controller, scen, vehicle, args.samples, args.seed,
                           args.mass_error, args.inertia_error, args.wind, args.duration,
                           executor=executor)
    if not args.json:
        runs = sum(s.runs for s in problem.samples)
        print(f'tune {args.controller}: {len(scen)} scenarios x {args.samples} samples = {runs} '
              f'runs per candidate, budget {args.budget} evaluations (first call compiles '
              f'numba, ~10 s)', file=sys.stderr)
    res = tune(problem, args.budget, args.seed, start, progress=not args.no_progress)
    veh_text = (f'{vehicle.mass:g} kg, inertia {list(vehicle.inertia)}, T/W '
                f'{vehicle.thrust_to_weight:.2f} ({args.vehicle})' if vehicle else
                'each scenario\'s own vehicle')
    wind = args.wind if args.wind is not None else 'scenario'
    p95_start = [round(x, 5) for x in res.start_parts['p95_rmse_m']]
    header = '\n'.join([
        f'Gains tuned by `quad-fntsmc tune` for controller {args.controller}.',
        'ROS 2 params file: --ros-args --params-file THIS (position_controller and '
        'attitude_controller sections);',
        'core: make_controller(name, vehicle, '
        'gains=quad_fntsmc.evaluation.tune.load_tuned(THIS)).',
        f'scenarios: {",".join(scen)}',
        f'vehicle: {veh_text}',
        f'samples per scenario: {args.samples}, seed {args.seed}, mass +-{args.mass_error:.0%}, '
        f'inertia +-{args.inertia_error:.0%}, wind {wind}, '
        f'duration {args.duration if args.duration else "scenario"}',
        f'budget {args.budget}: {res.evaluations} evaluations in {res.wall_time_s:.0f} s',
        f'cost (mean over scenarios of p95 RMSE + {CHATTER_WEIGHT:g} x chattering, + '
        f'{FAIL_WEIGHT:g} x failure fraction) [m]:',
        f'  start {res.start_cost:.6g}, tuned {res.best_cost:.6g}',
        f'  p95 RMSE per scenario [m]: start {p95_start}, '
        f'tuned {[round(x, 5) for x in res.best_parts["p95_rmse_m"]]}',
        f'  failures: start {res.start_parts["failures"]}/{res.start_parts["runs"]}, '
        f'tuned {res.best_parts["failures"]}/{res.best_parts["runs"]}',
        'tuned parameters (start -> tuned):',
        *[f'  {n}: {a:.6g} -> {b:.6g}' for n, a, b in changed_gains(res.start_gains,
                                                                     res.best_gains,
                                                                     res.params)],
    ])
    write_tuned_yaml(args.out, args.controller, res.best_gains, vehicle, header)
    if args.json:
        print(json.dumps({'controller': args.controller, 'out': str(args.out),
                          'start_cost': res.start_cost, 'best_cost': res.best_cost,
                          'evaluations': res.evaluations, 'wall_time_s': res.wall_time_s,
                          'start_parts': res.start_parts, 'best_parts': res.best_parts,
                          'changed': changed_gains(res.start_gains, res.best_gains,
                                                   res.params)}))
    else:
        print(header)
        print(f'wrote {args.out}')
    return 0
