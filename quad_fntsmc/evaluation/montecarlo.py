"""Monte Carlo evaluation: sample vehicles, winds and seeds, fly them in batches, summarise.

Sampling (:func:`sample_runs`), per run ``i`` of seed ``S``, from ``numpy.random.default_rng([S,
i])`` (so run i is the same whatever the number of runs, and a seed reproduces exactly):

- true mass = scenario's true mass x (1 + U(-p, p)), true inertia = scenario's true inertia x
  (1 + U(-q, q)) (one factor for the three axes, so the inertia stays physical); the controller
  keeps the scenario's *nominal* model: that difference is the model mismatch;
- mean wind of random horizontal direction U(0, 2 pi) and speed U(0, W) (W defaults to the
  scenario's mean wind speed), turbulence rms = max(scenario's rms, 0.25 x sampled speed) with the
  scenario's length scale (50 m if it has none), turbulence seed per run; the scenario's other
  disturbances (force/torque sinusoids) are kept;
- sensor-noise seed per run (the noise levels are the scenario's).

One sampled set is flown by every controller (paired comparison). Runs are flown by
:func:`fly_batch` in chunks with the compiled batch kernel ``sim.simulate_batch`` (the same
per-vehicle kernel as ``sim.run``; test_montecarlo checks a row against ``sim.run`` to 1e-9).

A run *fails* when it diverged (non-finite state, invalid controller output, or position error
above ``sim.DIVERGE_M``) or its position RMSE exceeds ``fail_rmse`` (default
:data:`FAIL_RMSE_M`). RMSE statistics (median, p95, max) are over the runs that did not diverge
(a diverged run's RMSE covers only its flight until divergence).
"""

import math
from dataclasses import dataclass, replace

import numpy as np

from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import CONTROLLER_NAMES, KIND, make_controller
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.evaluation.executor import INPROCESS_CHUNK, Batch, InProcess

FAIL_RMSE_M = 0.5
"""Default position RMSE [m] above which a completed run counts as a failure."""
DEFAULT_MASS_ERROR = 0.1
DEFAULT_INERTIA_ERROR = 0.1
GUST_PER_WIND = 0.25
"""Turbulence rms per m/s of sampled mean wind (lower bound; the scenario's rms if larger)."""
DEFAULT_CHUNK = INPROCESS_CHUNK
"""Runs per chunk in-process (on a cluster the default is sized to its workers)."""


# ---------------------------------------------------------------------------------------------
def retarget(scenario, vehicle):
    """``scenario`` for another vehicle: the controller's model becomes ``vehicle``, the true
    vehicle keeps the scenario's true/nominal mass and inertia ratios (e.g. +30 %)."""
    nom, true = scenario.controller_vehicle, scenario.vehicle
    mass_ratio = true.mass / nom.mass
    inertia_ratio = float(np.mean(np.array(true.inertia) / np.array(nom.inertia)))
    return scenario.with_(controller_vehicle=vehicle,
                          vehicle=vehicle.scaled(mass_ratio, inertia_ratio))


@dataclass
class Samples:
    """The sampled uncertainties of a Monte Carlo set (arrays of one entry per run).

    Attributes:
        scenario: the (possibly retargeted) Scenario; seed: the master seed.
        mass_error, inertia_error: the half-widths p, q (fractions); wind_max: W [m/s].
        mass_factor, inertia_factor: (n,) factors applied to the scenario's true vehicle.
        wind_speed [m/s], wind_direction [rad]: (n,); gust_rms [m/s]: (n,).
        dist_seed, noise_seed: (n,) int seeds; vehicles, disturbances: per-run objects.
    """

    scenario: object
    seed: int
    mass_error: float
    inertia_error: float
    wind_max: float
    mass_factor: np.ndarray
    inertia_factor: np.ndarray
    wind_speed: np.ndarray
    wind_direction: np.ndarray
    gust_rms: np.ndarray
    dist_seed: np.ndarray
    noise_seed: np.ndarray
    vehicles: list
    disturbances: list

    @property
    def runs(self):
        """Number of runs."""
        return len(self.vehicles)

    @property
    def masses(self):
        """(n,) sampled true masses [kg]."""
        return np.array([v.mass for v in self.vehicles])

    def description(self):
        """The sampling as a plain mapping (for JSON and the report)."""
        return {'scenario': self.scenario.name, 'runs': self.runs, 'seed': self.seed,
                'mass_error': self.mass_error, 'inertia_error': self.inertia_error,
                'wind_max_mps': self.wind_max,
                'true_mass_kg': [float(self.masses.min()), float(self.masses.max())],
                'nominal_mass_kg': self.scenario.controller_vehicle.mass}


def _fraction(name, value):
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v < 1.0):
        msg = f'{name}: {value!r} must be a fraction in [0, 1) (e.g. 0.2 = +-20 %)'
        raise ConfigError(msg)
    return v


def sample_runs(scenario, runs, seed=0, mass_error=DEFAULT_MASS_ERROR,
                inertia_error=DEFAULT_INERTIA_ERROR, wind=None):
    """Sample ``runs`` uncertain copies of ``scenario`` (a Scenario or its name); see module doc.

    ``mass_error``/``inertia_error`` are fractions (0.2 = +-20 %); ``wind`` the maximum mean wind
    speed W [m/s] (None: the scenario's horizontal mean wind speed).
    """
    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    runs = int(runs)
    if runs < 1:
        msg = f'runs: {runs} must be >= 1'
        raise ConfigError(msg)
    p = _fraction('mass_error', mass_error)
    q = _fraction('inertia_error', inertia_error)
    base = scenario.disturbance
    if wind is None:
        wind = math.hypot(base.wind_mean[0], base.wind_mean[1])
    wind = float(wind)
    if not (math.isfinite(wind) and 0.0 <= wind <= 50.0):
        msg = f'wind: {wind!r} must be in [0, 50] m/s'
        raise ConfigError(msg)
    base_rms = max(base.gust_intensity)
    length = base.gust_length if base_rms > 0 else (50.0, 50.0, 50.0)
    cols = {k: np.empty(runs) for k in ('m', 'i', 'ws', 'wd', 'g')}
    dseed = np.empty(runs, dtype=np.int64)
    nseed = np.empty(runs, dtype=np.int64)
    vehicles, dists = [], []
    for r in range(runs):
        rng = np.random.default_rng([int(seed), r])
        mf = 1.0 + rng.uniform(-p, p)
        jf = 1.0 + rng.uniform(-q, q)
        ws = rng.uniform(0.0, wind)
        wd = rng.uniform(0.0, 2.0 * math.pi)
        dseed[r] = rng.integers(0, 2 ** 31)
        nseed[r] = rng.integers(0, 2 ** 31)
        g = max(base_rms, GUST_PER_WIND * ws)
        cols['m'][r], cols['i'][r], cols['ws'][r], cols['wd'][r], cols['g'][r] = mf, jf, ws, wd, g
        vehicles.append(scenario.vehicle.scaled(mf, jf))
        dists.append(replace(base, wind_mean=(ws * math.cos(wd), ws * math.sin(wd), 0.0),
                             gust_intensity=g, gust_length=length, seed=int(dseed[r])))
    return Samples(scenario, int(seed), p, q, wind, cols['m'], cols['i'], cols['ws'], cols['wd'],
                   cols['g'], dseed, nseed, vehicles, dists)


# ---------------------------------------------------------------------------------------------
def prepare_batch(scenario, controller, vehicles, disturbances, seeds, gains=None):
    """The :class:`..executor.Batch` of one run per entry of ``vehicles`` / ``disturbances`` /
    ``seeds`` (true plant, wind, noise seed) with ``controller`` on ``scenario``'s nominal model
    and reference; ``gains`` as :func:`fly_batch`. Raises ConfigError for invalid input."""
    n = len(vehicles)
    if not (len(disturbances) == n and len(seeds) == n):
        msg = 'fly_batch: vehicles, disturbances and seeds must have the same length'
        raise ConfigError(msg)
    if controller not in KIND:
        msg = f'unknown controller {controller!r}; known: {", ".join(CONTROLLER_NAMES)}'
        raise ConfigError(msg)
    per_run = gains if isinstance(gains, (list, tuple)) else [gains] * n
    if len(per_run) != n:
        msg = f'fly_batch: {len(per_run)} gain sets for {n} runs'
        raise ConfigError(msg)
    ctrl_every, pos_every = sim.control_decimation(
        scenario.physics_rate_hz, scenario.control_rate_hz, scenario.position_rate_hz)
    dt_phys = 1.0 / scenario.physics_rate_hz
    dt_ctrl = dt_phys * ctrl_every
    n_ctrl = int(round(scenario.duration / dt_ctrl))
    ref_table = np.ascontiguousarray(scenario.trajectory.sample(np.arange(n_ctrl) * dt_ctrl))
    cache = {}
    pp, ap = [], []
    for g in per_run:
        key = id(g)
        if key not in cache:
            c = make_controller(controller, scenario.controller_vehicle, g,
                                scenario.control_rate_hz, scenario.position_rate_hz)
            cache[key] = (c.position.params, c.attitude.params, c.position.mem.size,
                          c.attitude.mem.size)
        pp.append(cache[key][0])
        ap.append(cache[key][1])
    pmem, amem = cache[id(per_run[0])][2], cache[id(per_run[0])][3]
    return Batch(
        kind=KIND[controller], ref_table=ref_table, dt_phys=dt_phys, ctrl_every=ctrl_every,
        pos_every=pos_every, metric_start=scenario.metric_start, pos_mem=pmem, att_mem=amem,
        x=np.stack([sim.initial_state_array(scenario.initial_state, v) for v in vehicles]),
        veh=np.stack([v.as_array() for v in vehicles]),
        dist=np.stack([d.as_array() for d in disturbances]),
        noise=np.tile(scenario.noise.as_array(), (n, 1)),
        seeds=np.asarray(seeds, dtype=np.int64), pos_params=np.stack(pp),
        att_params=np.stack(ap))


def figures(batch, acc):
    """The figure dicts (``sim.METRIC_KEYS`` + ``sim_time_s``) of a batch's acc rows."""
    dt_ctrl = batch.dt_phys * batch.ctrl_every
    out = []
    for i in range(acc.shape[0]):
        m = sim.figures_from_acc(acc[i], dt_ctrl)
        m['sim_time_s'] = float(acc[i, sim.A_T_END])
        out.append(m)
    return out


def fly_batches(batches, chunk=None, progress=None, executor=None):
    """Fly several :func:`prepare_batch` batches in one executor call (on a cluster their
    chunks are in flight together); returns ``(list of metrics lists, wall_time_s)``."""
    ex = executor if executor is not None else InProcess()
    accs, wall = ex.run(batches, chunk, progress)
    return [figures(b, a) for b, a in zip(batches, accs)], wall


def fly_batch(scenario, controller, vehicles, disturbances, seeds, gains=None,
              chunk=None, progress=None, executor=None):
    """Fly one run per entry of ``vehicles`` / ``disturbances`` / ``seeds`` (true plant, wind,
    noise seed) with ``controller`` on ``scenario``'s nominal model and reference.

    ``gains``: None (defaults), one mapping for every run, or a list with one mapping per run
    (e.g. a population of candidates in tuning; equal objects share one validated controller).
    Runs are integrated ``chunk`` at a time (None: the executor's choice, 100 in-process) by
    ``executor`` (None: in-process, ``sim.simulate_batch``; see :mod:`.executor`); ``progress``
    (e.g. a tqdm bar) gets ``update(k)`` after each chunk. Returns ``(metrics, wall_time_s)`` as
    ``sim.run_batch`` does; raises ConfigError for invalid gains.
    """
    batch = prepare_batch(scenario, controller, vehicles, disturbances, seeds, gains)
    metrics, wall = fly_batches([batch], chunk, progress, executor)
    return metrics[0], wall


def vehicle_steps(metrics, physics_rate_hz):
    """Physics steps actually integrated by a list of runs (diverged runs stop early)."""
    return float(sum(m['sim_time_s'] for m in metrics) * physics_rate_hz)


# ---------------------------------------------------------------------------------------------
def summarise(metrics, fail_rmse=FAIL_RMSE_M):
    """Distribution figures of one controller's runs (list of figure dicts).

    Returns a mapping: runs, diverged, failures, failure_rate, divergence_rate, rmse_median_m,
    rmse_p95_m, rmse_max_m (over the runs that did not diverge; NaN if none), and the medians of
    thrust_tv_n_per_s, torque_tv_nm_per_s, saturated_fraction, rmse_attitude_rad.
    """
    n = len(metrics)
    div = np.array([m['diverged'] for m in metrics], dtype=bool)
    rmse = np.array([m['rmse_position_m'] for m in metrics])
    ok = ~div
    fail = div | (rmse > fail_rmse) | ~np.isfinite(rmse)
    r_ok = rmse[ok]

    def med(key):
        v = np.array([m[key] for m in metrics])[ok]
        return float(np.median(v)) if v.size else float('nan')

    nan = float('nan')
    return {
        'runs': n,
        'diverged': int(div.sum()),
        'failures': int(fail.sum()),
        'failure_rate': float(fail.mean()) if n else nan,
        'divergence_rate': float(div.mean()) if n else nan,
        'fail_rmse_m': float(fail_rmse),
        'rmse_median_m': float(np.median(r_ok)) if r_ok.size else nan,
        'rmse_p95_m': float(np.percentile(r_ok, 95)) if r_ok.size else nan,
        'rmse_max_m': float(r_ok.max()) if r_ok.size else nan,
        'rmse_attitude_median_rad': med('rmse_attitude_rad'),
        'thrust_tv_median_n_per_s': med('thrust_tv_n_per_s'),
        'torque_tv_median_nm_per_s': med('torque_tv_nm_per_s'),
        'saturated_fraction_median': med('saturated_fraction'),
    }


@dataclass
class MonteCarloResult:
    """Outcome of :func:`run_montecarlo`.

    Attributes:
        samples: the Samples flown; controllers: names in order; metrics: name -> list of figure
        dicts (row i = run i for every controller); summary: name -> :func:`summarise` mapping;
        wall_time_s: name -> wall time of the integration [s]; vehicle_steps: name -> physics
        steps integrated.
    """

    samples: Samples
    controllers: list
    metrics: dict
    summary: dict
    wall_time_s: dict
    vehicle_steps: dict

    def to_json(self):
        """One JSON-able mapping (NaN -> None)."""
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v
        return {
            'sampling': self.samples.description(),
            'controllers': {c: {k: clean(v) for k, v in self.summary[c].items()}
                            for c in self.controllers},
            'wall_time_s': self.wall_time_s,
            'vehicle_steps_per_s': {c: self.vehicle_steps[c] / max(self.wall_time_s[c], 1e-12)
                                    for c in self.controllers},
        }


def parse_controllers(text):
    """``'a,b'`` or ``'all'`` -> list of controller names (validated)."""
    names = list(CONTROLLER_NAMES) if text in ('all', '') else [s.strip() for s in text.split(',')
                                                                 if s.strip()]
    for n in names:
        if n not in KIND:
            msg = f'unknown controller {n!r}; known: {", ".join(CONTROLLER_NAMES)}'
            raise ConfigError(msg)
    return names


def run_montecarlo(scenario, controllers, runs, seed=0, mass_error=DEFAULT_MASS_ERROR,
                   inertia_error=DEFAULT_INERTIA_ERROR, wind=None, gains=None,
                   fail_rmse=FAIL_RMSE_M, chunk=None, progress=False, vehicle=None,
                   executor=None):
    """Sample once, fly every controller on the same samples, summarise.

    ``controllers``: a name, a list of names or ``'a,b'``; ``gains``: optional mapping
    controller name -> gains; ``vehicle``: optional VehicleParams to :func:`retarget` the
    scenario to; ``progress``: show a tqdm bar (stderr); ``chunk``/``executor``: as
    :func:`fly_batch` (a cluster, :mod:`.executor`).
    """
    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    if vehicle is not None:
        scenario = retarget(scenario, vehicle)
    names = parse_controllers(controllers) if isinstance(controllers, str) else list(controllers)
    samples = sample_runs(scenario, runs, seed, mass_error, inertia_error, wind)
    metrics, summary, wall, steps = {}, {}, {}, {}
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=samples.runs * len(names), unit='run', desc=scenario.name,
                   dynamic_ncols=True)
    try:
        for name in names:
            if bar is not None:
                bar.set_postfix_str(name)
            m, w = fly_batch(scenario, name, samples.vehicles, samples.disturbances,
                             list(samples.noise_seed), (gains or {}).get(name), chunk, bar,
                             executor)
            metrics[name], wall[name] = m, w
            steps[name] = vehicle_steps(m, scenario.physics_rate_hz)
            summary[name] = summarise(m, fail_rmse)
    finally:
        if bar is not None:
            bar.close()
    return MonteCarloResult(samples, names, metrics, summary, wall, steps)


# ---------------------------------------------------------------------------------------------
TABLE_COLUMNS = (
    ('controller', 'controller', '{}'),
    ('rmse_median_m', 'RMSE median [m]', '{:.4f}'),
    ('rmse_p95_m', 'RMSE p95 [m]', '{:.4f}'),
    ('rmse_max_m', 'RMSE worst [m]', '{:.4f}'),
    ('failure_rate', 'failed', '{:.1%}'),
    ('divergence_rate', 'diverged', '{:.1%}'),
    ('thrust_tv_median_n_per_s', 'thrust TV [N/s]', '{:.2f}'),
    ('torque_tv_median_nm_per_s', 'torque TV [N m/s]', '{:.3f}'),
    ('saturated_fraction_median', 'saturated', '{:.1%}'),
)


def table_rows(result):
    """Formatted cells (list of lists, header first) of a MonteCarloResult."""
    rows = [[c[1] for c in TABLE_COLUMNS]]
    for name in result.controllers:
        s = dict(result.summary[name], controller=name)
        rows.append([('n/a' if isinstance(s[k], float) and not math.isfinite(s[k])
                      else fmt.format(s[k])) for k, _, fmt in TABLE_COLUMNS])
    return rows


def format_table(result, markdown=False):
    """The summary table as text (aligned columns) or markdown."""
    rows = table_rows(result)
    if markdown:
        lines = ['| ' + ' | '.join(rows[0]) + ' |',
                 '|' + '|'.join(['---'] + ['---:'] * (len(rows[0]) - 1)) + '|']
        lines += ['| ' + ' | '.join(r) + ' |' for r in rows[1:]]
        return '\n'.join(lines)
    width = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return '\n'.join('  '.join(c.ljust(w) if i == 0 else c.rjust(w)
                               for i, (c, w) in enumerate(zip(r, width))) for r in rows)


def plot_distributions(result, path, title=None):
    """Box plots per controller (position RMSE on a log scale, torque TV), paired runs; PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = result.controllers
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    s = result.samples
    fig.suptitle(title or (f'{s.scenario.name}: {s.runs} runs, seed {s.seed}, mass '
                           f'+-{s.mass_error:.0%}, inertia +-{s.inertia_error:.0%}, '
                           f'wind <= {s.wind_max:.1f} m/s'))
    for ax, key, label, log in ((axes[0], 'rmse_position_m', 'position RMSE [m]', True),
                                (axes[1], 'torque_tv_nm_per_s', 'torque TV [N m/s]', True)):
        data = []
        for n in names:
            v = np.array([m[key] for m in result.metrics[n] if not m['diverged']])
            data.append(v if v.size else np.array([np.nan]))
        ax.boxplot(data, whis=(5, 95), showfliers=True,
                   flierprops={'markersize': 2, 'alpha': 0.4})
        ax.set_xticks(range(1, len(names) + 1), names)
        if log:
            ax.set_yscale('log')
        ax.set_ylabel(label)
        ax.grid(True, which='both', axis='y', alpha=0.3)
    for i, n in enumerate(names):
        fr = result.summary[n]['failure_rate']
        axes[0].annotate(f'failed {fr:.1%}', (i + 1, 1.0), xycoords=('data', 'axes fraction'),
                         xytext=(0, -12), textcoords='offset points', ha='center', fontsize=8)
    axes[0].axhline(result.summary[names[0]]['fail_rmse_m'], color='r', lw=0.8, ls='--',
                    label='failure threshold')
    axes[0].legend(loc='lower right', fontsize=8)
    fig.text(0.5, 0.01, 'boxes: quartiles, whiskers: 5-95 %, dots: beyond; diverged runs '
             'excluded (counted as failed)', ha='center', fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
