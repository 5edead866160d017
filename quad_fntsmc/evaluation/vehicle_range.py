"""Monte Carlo over the vehicle range: one set of default gains from 25 g to 5 kg.

Each sample ``i`` of seed ``S`` draws from ``numpy.random.default_rng([S, i])`` (so a sample does
not depend on how many are drawn):

- mass log-uniform in :data:`MASS_KG`, rotor time constant (up = down) uniform in
  :data:`TAU_S`, thrust-to-weight uniform in :data:`TWR`, control rate (attitude and position
  loops) one of :data:`RATES_HZ`;
- the geometry of the reference scaled to the mass (:func:`scaled_vehicle`); drag and rotor
  inertia left to ``VehicleParams`` (scaled from mass and arm);
- every other sample *mismatched*: the true vehicle's mass and inertia are the nominal's times
  U(1 - :data:`MISMATCH`, 1 + :data:`MISMATCH`), the controller keeps the nominal model;
- the reference: ``figure8`` (1.5 x 0.75 m) at 0.8 rad/s x sqrt(r_p) of the vehicle
  (``core.scenarios.agile``), from hover, 25 s, figures after 5 s.

Every controller flies the same samples, with its default gains scheduled from the nominal
vehicle and the rate (core/schedule.py); no gains per class. Samples are grouped in
:data:`CLASSES` by nominal mass for the tables. A run *diverges* as ``sim`` defines it (non-finite
state, invalid output, or 5 m of error).
"""

import math
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from quad_fntsmc.core import sim
from quad_fntsmc.core.scenarios import agile, get_scenario
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.evaluation import montecarlo as mc
from quad_fntsmc.evaluation.executor import InProcess

MASS_KG = (0.025, 5.0)
TAU_S = (0.005, 0.1)
TWR = (1.6, 5.0)
RATES_HZ = (250.0, 500.0, 1000.0)
MISMATCH = 0.3
"""A mismatched sample's true mass and inertia are the nominal's x U(0.7, 1.3)."""
CLASSES = (('micro', 0.0, 0.1), ('small', 0.1, 1.0), ('medium', 1.0, 3.0), ('heavy', 3.0, math.inf))
"""(name, lowest mass, highest mass) [kg] of the classes the tables group the samples in."""
CONTROLLERS = ('fntsmc_rbfnn', 'pid', 'se3')


def scaled_vehicle(mass, tau, twr):
    """The reference geometrically scaled to ``mass`` [kg]: arm ~ m^(1/3), inertia ~ m^(5/3),
    rotor speed limit ~ m^(-1/6) (rotor tip speed scaling, 2180 rad/s at 30 g, the Crazyflie's
    is 2500), k_f for thrust-to-weight ``twr``, c_m ~ arm^(1/2) (0.03 m at 30 g), both rotor
    time constants ``tau`` [s]; drag and rotor inertia left out (VehicleParams scales them)."""
    ref = VehicleParams()
    k = mass / ref.mass
    arm = ref.arm_length * k ** (1 / 3)
    omega_max = ref.omega_max * k ** (-1 / 6)
    return VehicleParams(mass=mass, inertia=tuple(i * k ** (5 / 3) for i in ref.inertia),
                         arm_length=arm, k_f=twr * mass * ref.gravity / (4.0 * omega_max ** 2),
                         c_m=ref.c_m * math.sqrt(arm / ref.arm_length), omega_max=omega_max,
                         tau_up=tau, tau_down=tau)


@dataclass(frozen=True)
class Sample:
    """One sampled vehicle: nominal model, true plant, control rate [Hz], mismatch factor."""

    index: int
    nominal: VehicleParams
    true: VehicleParams
    rate_hz: float
    mismatch: float

    @property
    def mass_class(self):
        """Name of the :data:`CLASSES` entry of the nominal mass."""
        return next(n for n, lo, hi in CLASSES if lo <= self.nominal.mass < hi)

    def scenario(self):
        """The figure8 flight of this sample (module doc)."""
        base = get_scenario('figure8')
        return base.with_(name=f'vehicle_range_{self.index}', vehicle=self.true,
                          controller_vehicle=self.nominal, control_rate_hz=self.rate_hz,
                          position_rate_hz=self.rate_hz,
                          trajectory_params=agile(base.trajectory_params, self.nominal))


def sample_range(n, seed=0):
    """``n`` samples (module doc)."""
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        mass = math.exp(rng.uniform(math.log(MASS_KG[0]), math.log(MASS_KG[1])))
        tau = rng.uniform(*TAU_S)
        twr = rng.uniform(*TWR)
        rate = float(RATES_HZ[rng.integers(len(RATES_HZ))])
        factor = rng.uniform(1.0 - MISMATCH, 1.0 + MISMATCH)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')          # a twr below 1.5 after mismatch is meant
            nominal = scaled_vehicle(mass, tau, twr)
            mismatch = factor if i % 2 else 1.0
            true = nominal.scaled(mismatch, mismatch) if i % 2 else nominal
        out.append(Sample(i, nominal, true, rate, mismatch))
    return out


def _row(s, c, metrics):
    return {'index': s.index, 'class': s.mass_class, 'mass_kg': s.nominal.mass,
            'tau_s': s.nominal.tau_up, 'twr': s.nominal.thrust_to_weight,
            'rate_hz': s.rate_hz, 'mismatch': s.mismatch, 'controller': c,
            'rmse_position_m': metrics['rmse_position_m'],
            'diverged': bool(metrics['diverged'])}


def fly(samples, controllers=CONTROLLERS, threads=2, executor=None):
    """Fly every sample with every controller; returns a list of row dicts (sample fields,
    controller, ``rmse_position_m``, ``diverged``).

    In-process (``executor`` None or InProcess): ``sim.run`` per flight in ``threads`` threads.
    On a cluster (``evaluation.executor.DaskExecutor``): each flight is a one-run batch (its own
    vehicle, rate and reference) through the executor; the same kernel per flight, so the same
    rows.
    """
    jobs = [(s, c) for s in samples for c in controllers]
    if executor is not None and not isinstance(executor, InProcess):
        batches = []
        for s, c in jobs:
            sc = s.scenario()
            batches.append(mc.prepare_batch(sc, c, [sc.vehicle], [sc.disturbance], [sc.seed]))
        flown, _ = mc.fly_batches(batches, executor=executor)
        return [_row(s, c, m[0]) for (s, c), m in zip(jobs, flown)]

    def one(job):
        s, c = job
        return _row(s, c, sim.run(s.scenario(), c, log=False).metrics)

    with ThreadPoolExecutor(max(int(threads), 1)) as ex:
        return list(ex.map(one, jobs))


def summarise(rows):
    """``{(class, controller): {'runs', 'diverged', 'median_cm', 'p95_cm', 'max_cm'}}`` (RMSE
    statistics over the runs that did not diverge) plus ``('all', controller)``."""
    out = {}
    names = [n for n, _, _ in CLASSES] + ['all']
    for cls in names:
        for c in dict.fromkeys(r['controller'] for r in rows):
            sel = [r for r in rows if r['controller'] == c and cls in ('all', r['class'])]
            if not sel:
                continue
            ok = np.array([r['rmse_position_m'] for r in sel if not r['diverged']]) * 100.0
            out[(cls, c)] = {'runs': len(sel), 'diverged': sum(r['diverged'] for r in sel),
                             'median_cm': float(np.median(ok)) if ok.size else math.nan,
                             'p95_cm': float(np.percentile(ok, 95)) if ok.size else math.nan,
                             'max_cm': float(ok.max()) if ok.size else math.nan}
    return out


def format_table(summary):
    """A markdown table of :func:`summarise`."""
    lines = ['| class | controller | runs | diverged | RMSE median [cm] | p95 [cm] | max [cm] |',
             '|---|---|---:|---:|---:|---:|---:|']
    for (cls, c), v in summary.items():
        lines.append(f"| {cls} | {c} | {v['runs']} | {v['diverged']} | {v['median_cm']:.2f} | "
                     f"{v['p95_cm']:.2f} | {v['max_cm']:.2f} |")
    return '\n'.join(lines)


def plot(rows, path):
    """RMSE against nominal mass, one marker per controller, diverged runs at the top."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for c, marker in zip(dict.fromkeys(r['controller'] for r in rows), 'os^v'):
        sel = [r for r in rows if r['controller'] == c]
        ok = [r for r in sel if not r['diverged']]
        ax.scatter([r['mass_kg'] for r in ok], [100 * r['rmse_position_m'] for r in ok], s=12,
                   marker=marker, label=c, alpha=0.7)
        bad = [r for r in sel if r['diverged']]
        if bad:
            ax.scatter([r['mass_kg'] for r in bad], [500.0] * len(bad), marker='x', color='k')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('nominal mass [kg]')
    ax.set_ylabel('position RMSE [cm] (x: diverged)')
    ax.set_title('figure8 over the vehicle range, default gains scheduled')
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
