"""The accuracy–chattering front (issue 11, item 5): RMSE against control total variation.

The seed paper claims the RBF network lets the switching gain stay small and so cuts chattering.
A table at fixed gains cannot test that (a controller may chatter less because it tracks worse),
so every controller's *robustness gain* is swept along a one-parameter family, and the chattering
is compared at equal error: at the position RMSE that fntsmc_rbfnn reaches with its defaults.

Families (knob ``lam`` [-], log-spaced, ``lam = 1`` is exactly the default gains):

- fntsmc_rbfnn, fntsmc: both halves' power reaching gain ``k2 = lam k2_default``, and the robust
  tanh (switching) term switched on above the default, ``k_s = KS_SLOPE (lam - 1)+`` per axis
  (:data:`KS_SLOPE`: 0.25 m/s^2 per unit of ``lam`` in the position half, 1.25 rad/s^2 in the
  attitude half; the defaults have ``k_s = 0``, so a plain scale could not move it). ``eps_b``,
  ``k1``, ``beta`` (the cascade rule P9) are untouched.
- pid: the integral and derivative gains of the velocity loop (``ki_xy``, ``ki_z``, ``kd_xy``,
  ``kd_z``) and of the rate loop (``ki_rp``, ``kd_rp``, ``ki_yaw``, ``kd_yaw``) times ``lam``.
- se3: the position and velocity gains ``kx``, ``kv`` times ``lam`` (the position half's
  robustness: SE(3) has no integral or switching term).

The grid is ``2^(k / STEPS_PER_OCTAVE)`` from :data:`LAMBDA_MIN` up to the largest ``lam`` whose
gains stay inside their validated ranges (``GainSpec.high``, e.g. pid ``ki_xy <= 50`` caps it at
2.5), at most :data:`LAMBDA_MAX`; that largest value is added as the last point.

Runs: each (scenario, controller, knob) point flies ``seeds`` noise seeds (``scenario.seed + i``)
on the scenario's own vehicle, model error and disturbance; a scenario without sensor noise and
turbulence is deterministic and flies one seed (more would repeat the same run). A point's figures
are the means over its seeds; a point with any diverged run is *unstable* and is left off the
curve (the curve is not drawn across it). Batches go through ``evaluation.executor`` like the
Monte Carlo's.

Equal error (:func:`chattering_at`): along a curve ordered by ``lam``, the least TV at which the
RMSE is at most the target, taking the points and the crossings of the target between two
neighbouring stable points (log RMSE linear in the segment's parameter, TV linear in it). A curve
that never gets down to the target "cannot reach" it; its best RMSE is reported instead.
"""

import csv
import math
from dataclasses import dataclass

import numpy as np

from quad_fntsmc.core.controllers import groups, load_default_gains, validate_controller_gains
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.evaluation import montecarlo as mc

SCENARIOS = ('helix_disturbed', 'helix_noise')
CONTROLLERS = ('fntsmc_rbfnn', 'fntsmc', 'pid', 'se3')
REFERENCE = 'fntsmc_rbfnn'
"""The controller whose default RMSE sets the equal-error level."""
DEFAULT_SEEDS = 5
"""Noise seeds per point on a scenario with noise or turbulence."""
LAMBDA_MIN = 0.125
LAMBDA_MAX = 8.0
STEPS_PER_OCTAVE = 3
KS_SLOPE = {'position': 0.25, 'attitude': 1.25}
"""k_s per unit of ``lam`` above 1 [m/s^2 position, rad/s^2 attitude] (FNTSMC families)."""
SCALED = {
    'fntsmc_rbfnn': (('position', 'fntsmc', ('k2',)), ('attitude', 'fntsmc', ('k2',))),
    'fntsmc': (('position', 'fntsmc', ('k2',)), ('attitude', 'fntsmc', ('k2',))),
    'pid': (('position', 'velocity', ('ki_xy', 'ki_z', 'kd_xy', 'kd_z')),
            ('attitude', 'rate', ('ki_rp', 'kd_rp', 'ki_yaw', 'kd_yaw'))),
    'se3': (('position', 'position', ('kx', 'kv')),),
}
"""Gains multiplied by ``lam``: controller -> ((half, group, names), ...)."""
KNOB_TEXT = {
    'fntsmc_rbfnn': 'k2 x lam (both halves), k_s = (0.25 m/s^2, 1.25 rad/s^2) x (lam - 1)+',
    'fntsmc': 'k2 x lam (both halves), k_s = (0.25 m/s^2, 1.25 rad/s^2) x (lam - 1)+',
    'pid': 'velocity and rate loop ki, kd x lam',
    'se3': 'kx, kv x lam',
}
METRICS = (('rmse', 'rmse_position_m'), ('thrust_tv', 'thrust_tv_n_per_s'),
           ('torque_tv', 'torque_tv_nm_per_s'))
TV_LABEL = {'thrust_tv': 'thrust TV [N/s]', 'torque_tv': 'torque TV [N m/s]'}
TIE = 0.05
"""TV ratios within 1 +- TIE of the reference's count as equal in the statement [-]."""


# ---------------------------------------------------------------------------------------------
def family_gains(controller, lam):
    """Gain overrides ``{'position': {...}, 'attitude': {...}}`` of ``controller`` at knob
    ``lam`` [-] (``lam = 1``: the defaults; see the module doc for the families). Not validated
    here (:func:`validated_family`; the runs validate when their controllers are built)."""
    lam = float(lam)
    if not lam > 0.0:
        msg = f'front: knob {lam!r} must be > 0'
        raise ConfigError(msg)
    base = load_default_gains(controller)
    out = {}
    for half, group, names in SCALED[controller]:
        grp = out.setdefault(half, {}).setdefault(group, {})
        for name in names:
            grp[name] = _scaled(base[half][group][name], lam)
    if controller in ('fntsmc_rbfnn', 'fntsmc'):
        for half, slope in KS_SLOPE.items():
            out[half]['fntsmc']['k_s'] = [slope * max(0.0, lam - 1.0)] * 3
    return out


def _scaled(value, lam):
    if isinstance(value, (list, tuple)):
        return [lam * float(v) for v in value]
    return lam * float(value)


def lambda_max(controller):
    """Largest knob whose scaled gains stay inside their validated ranges (at most LAMBDA_MAX)."""
    base = load_default_gains(controller)
    top = LAMBDA_MAX
    for half, group, names in SCALED[controller]:
        specs = groups(controller, half)[group].specs
        for name in names:
            spec = next(s for s in specs if s.name == name)
            v = np.atleast_1d(np.asarray(base[half][group][name], float))
            if np.any(v > 0.0):
                top = min(top, spec.high / float(v.max()))
    return top


def knob_grid(controller):
    """The knob values [-] of ``controller``'s sweep (increasing, containing 1 exactly)."""
    top = lambda_max(controller)
    kmin = int(round(math.log2(LAMBDA_MIN) * STEPS_PER_OCTAVE))
    grid = []
    k = kmin
    while 2.0 ** (k / STEPS_PER_OCTAVE) <= top * (1 + 1e-12):
        grid.append(2.0 ** (k / STEPS_PER_OCTAVE) if k else 1.0)
        k += 1
    if grid[-1] < top * (1 - 1e-9):
        grid.append(float(top))
    return np.array(grid)


def validated_family(controller, lam):
    """The complete validated gains at ``lam`` (raises ConfigError outside the ranges)."""
    return validate_controller_gains(controller, family_gains(controller, lam))


def scenario_seeds(scenario, seeds=DEFAULT_SEEDS):
    """Noise seeds of ``scenario``: ``seeds`` of them, or one if the scenario is deterministic
    (no sensor noise, no turbulence)."""
    noisy = np.any(np.asarray(scenario.noise.as_array()) != 0.0)
    turbulent = np.any(np.asarray(scenario.disturbance.gust_intensity, float) != 0.0)
    n = int(seeds) if (noisy or turbulent) else 1
    return [int(scenario.seed) + i for i in range(max(n, 1))]


def _scenario(name, duration):
    sc = get_scenario(name)
    if duration is not None and duration < sc.duration:
        sc = sc.with_(duration=duration, metric_start=min(sc.metric_start, 0.5 * duration))
    return sc


# ---------------------------------------------------------------------------------------------
@dataclass
class Curve:
    """One controller's front on one scenario (arrays over the knob, increasing).

    Attributes: knob [-]; rmse [m], thrust_tv [N/s], torque_tv [N m/s] (means over the seeds);
    diverged: runs of the point that diverged [-]; runs: runs per point; stable: no run diverged.
    """

    scenario: str
    controller: str
    knob: np.ndarray
    rmse: np.ndarray
    thrust_tv: np.ndarray
    torque_tv: np.ndarray
    diverged: np.ndarray
    runs: int

    @property
    def stable(self):
        return self.diverged == 0

    @property
    def default_index(self):
        return int(np.argmin(np.abs(self.knob - 1.0)))

    def default(self, key):
        """The default point's figure ``key`` ('rmse', 'thrust_tv', 'torque_tv')."""
        return float(getattr(self, key)[self.default_index])


def sweep(scenarios=SCENARIOS, controllers=CONTROLLERS, seeds=DEFAULT_SEEDS, duration=None,
          executor=None, progress=None, knobs=None):
    """Fly every (scenario, controller, knob, seed) run; returns ``({(scenario, controller):
    Curve}, wall_time_s)``. All batches go to ``executor`` in one call (None: in-process).

    ``duration`` [s]: shorten the scenarios (tests; figures from min(5 s, duration / 2));
    ``knobs``: optional ``{controller: increasing knob values}`` instead of :func:`knob_grid`.
    """
    if int(seeds) < 1:
        msg = f'front: seeds {seeds!r} must be >= 1'
        raise ConfigError(msg)
    batches, keys = [], []
    for s in scenarios:
        sc = _scenario(s, duration)
        seed_list = scenario_seeds(sc, seeds)
        for c in controllers:
            knobs_c = np.asarray((knobs or {}).get(c, knob_grid(c)), float)
            per_point = [family_gains(c, lam) for lam in knobs_c]
            gains = [g for g in per_point for _ in seed_list]
            n = len(gains)
            batches.append(mc.prepare_batch(sc, c, [sc.vehicle] * n, [sc.disturbance] * n,
                                            seed_list * len(knobs_c), gains))
            keys.append((s, c, knobs_c, len(seed_list)))
    metrics, wall = mc.fly_batches(batches, progress=progress, executor=executor)
    curves = {}
    for (s, c, knobs, k), rows in zip(keys, metrics):
        fig = {name: np.array([r[key] for r in rows]).reshape(len(knobs), k).mean(axis=1)
               for name, key in METRICS}
        div = np.array([bool(r['diverged']) for r in rows]).reshape(len(knobs), k).sum(axis=1)
        curves[(s, c)] = Curve(s, c, knobs, fig['rmse'], fig['thrust_tv'], fig['torque_tv'],
                               div, k)
    return curves, wall


# ---------------------------------------------------------------------------------------------
def chattering_at(knob, rmse, tv, target, stable=None):
    """The least ``tv`` along a curve at which its RMSE is at most ``target``.

    ``knob``, ``rmse`` [m], ``tv`` (any unit): arrays ordered by the knob; ``stable``: mask of
    the points on the curve (default all). Candidates: stable points with ``rmse <= target`` and
    the crossings of ``target`` inside a segment between two neighbouring stable points (log
    RMSE and log knob linear in the segment's parameter u, ``tv`` linear in u).

    Returns a dict: ``reached`` (bool), ``tv`` and ``knob`` of the least-TV candidate (NaN if not
    reached), ``best_rmse`` and ``best_knob``, ``best_tv`` (the lowest-RMSE stable point).
    """
    knob = np.asarray(knob, float)
    rmse = np.asarray(rmse, float)
    tv = np.asarray(tv, float)
    ok = np.ones(knob.size, bool) if stable is None else np.asarray(stable, bool)
    ok = ok & np.isfinite(rmse) & np.isfinite(tv) & (rmse > 0)
    out = {'reached': False, 'tv': math.nan, 'knob': math.nan, 'best_rmse': math.nan,
           'best_knob': math.nan, 'best_tv': math.nan}
    if not ok.any():
        return out
    idx = np.nonzero(ok)[0]
    b = idx[np.argmin(rmse[idx])]
    out.update(best_rmse=float(rmse[b]), best_knob=float(knob[b]), best_tv=float(tv[b]))
    cands = [(float(tv[i]), float(knob[i])) for i in idx if rmse[i] <= target]
    lt = math.log(target)
    for i in range(knob.size - 1):
        if not (ok[i] and ok[i + 1]):
            continue
        la, lb = math.log(rmse[i]), math.log(rmse[i + 1])
        if (la - lt) * (lb - lt) < 0.0:
            u = (lt - la) / (lb - la)
            kn = math.exp((1 - u) * math.log(knob[i]) + u * math.log(knob[i + 1]))
            cands.append((float((1 - u) * tv[i] + u * tv[i + 1]), kn))
    if cands:
        t, k = min(cands)
        out.update(reached=True, tv=t, knob=k)
    return out


def equal_error(curves, scenarios=SCENARIOS, controllers=CONTROLLERS, reference=REFERENCE):
    """``{scenario: {'target': m, controller: {'thrust_tv': chattering_at(...), 'torque_tv':
    ...}}}`` at the reference's default RMSE on each scenario."""
    out = {}
    for s in scenarios:
        target = curves[(s, reference)].default('rmse')
        row = {'target': target}
        for c in controllers:
            cv = curves[(s, c)]
            row[c] = {key: chattering_at(cv.knob, cv.rmse, getattr(cv, key), target, cv.stable)
                      for key in TV_LABEL}
        out[s] = row
    return out


# ---------------------------------------------------------------------------------------------
def statement(curves, eq, scenarios=SCENARIOS, controllers=CONTROLLERS, reference=REFERENCE):
    """The findings as text, built from the numbers only (one paragraph per scenario + verdict)."""
    paras, verdicts = [], {}
    others = [c for c in controllers if c != reference]
    for s in scenarios:
        ref = curves[(s, reference)]
        target = eq[s]['target']
        rt, rq = ref.default('thrust_tv'), ref.default('torque_tv')
        txt = [f'**{s}**: {reference} with its defaults reaches {target * 1e3:.2f} mm at thrust '
               f'TV {rt:.3g} N/s and torque TV {rq:.3g} N m/s.']
        beaten = {}
        parts = []
        for c in others:
            e = eq[s][c]
            if not e['thrust_tv']['reached']:
                b = e['thrust_tv']
                parts.append(f'{c} cannot reach it (best {b["best_rmse"] * 1e3:.3g} mm, at lam '
                             f'{b["best_knob"]:.3g})')
                continue
            seg = []
            for key, unit in (('thrust_tv', 'N/s'), ('torque_tv', 'N m/s')):
                v = e[key]['tv']
                ratio = v / (rt if key == 'thrust_tv' else rq)
                seg.append(f'{key.split("_")[0]} TV {v:.3g} {unit} (x{ratio:.2f})')
                if ratio < 1.0 - TIE:
                    beaten.setdefault(c, []).append(f'{key.split("_")[0]} TV x{ratio:.2f}')
            parts.append(f'{c} needs ' + ' and '.join(seg)
                         + f' (lam {e["thrust_tv"]["knob"]:.3g})')
        txt.append('At that error ' + '; '.join(parts) + '.')
        for c in others:
            cv = curves[(s, c)]
            if cv.default('thrust_tv') < rt and cv.default('rmse') > target:
                txt.append(f'With default gains {c} has less thrust TV '
                           f'({cv.default("thrust_tv"):.3g} N/s) at '
                           f'{cv.default("rmse") / target:.3g} x the RMSE.')
        own = [(key, eq[s][reference][key]['tv'], ref.default(key)) for key in TV_LABEL]
        lower = [f'{key.split("_")[0]} TV {v:.3g}' for key, v, d in own if v < d * (1 - 1e-9)]
        if lower:
            txt.append(f'{reference}\'s own family reaches that error with less: '
                       + ', '.join(lower) + '.')
        lo = int(np.argmin(ref.knob))
        if ref.stable[lo]:
            txt.append(f'Along its family, from lam {ref.knob[lo]:.3g} to 1 its RMSE goes '
                       f'{ref.rmse[lo] * 1e3:.3g} -> {target * 1e3:.3g} mm while its thrust TV '
                       f'goes {ref.thrust_tv[lo]:.3g} -> {rt:.3g} N/s and its torque TV '
                       f'{ref.torque_tv[lo]:.3g} -> {rq:.3g} N m/s.')
        if not beaten:
            verdicts[s] = 'least'
            txt.append(f'At equal error {reference} chatters least here (thrust and torque TV; '
                       f'ratios within {TIE:.0%} count as equal).')
        else:
            verdicts[s] = 'beaten'
            who = '; '.join(f'{c} ({", ".join(v)})' for c, v in beaten.items())
            txt.append(f'At equal error {reference} does not chatter least here: {who} at the '
                       'same RMSE.')
        paras.append(' '.join(txt))
    if all(v == 'least' for v in verdicts.values()):
        v = (f'The front supports the seed\'s claim on {" and ".join(scenarios)}: at the error '
             f'{reference} gets with its defaults, no other controller chatters less.')
    elif not any(v == 'least' for v in verdicts.values()):
        v = (f'The front does not support the seed\'s claim: on every scenario another '
             f'controller reaches {reference}\'s error with less total variation.')
    else:
        yes = [s for s, v in verdicts.items() if v == 'least']
        no = [s for s, v in verdicts.items() if v != 'least']
        v = (f'The front supports the seed\'s claim on {", ".join(yes)} (at equal error no other '
             f'controller chatters less) but not on {", ".join(no)}.')
    span = []
    for s in scenarios:
        d = [curves[(s, c)].default('thrust_tv') for c in controllers]
        span.append(f'{s} {min(d):.3g}-{max(d):.3g} N/s')
    v += (' Scale: the default gains\' thrust TV spans ' + ', '.join(span) + ' over the '
          'controllers.')
    return '\n\n'.join(paras + [v]), verdicts


def equal_error_table(curves, eq, scenarios=SCENARIOS, controllers=CONTROLLERS):
    """Markdown rows: scenario, controller, default RMSE and TV, then the TV at the target."""
    rows = []
    for s in scenarios:
        for c in controllers:
            cv = curves[(s, c)]
            e = eq[s][c]
            if e['thrust_tv']['reached']:
                tail = [f'{e["thrust_tv"]["knob"]:.3g}', f'{e["thrust_tv"]["tv"]:.3g}',
                        f'{e["torque_tv"]["tv"]:.3g}']
            else:
                tail = [f'cannot (best {e["thrust_tv"]["best_rmse"] * 1e3:.3g} mm)', '-', '-']
            rows.append([s, c, f'{cv.default("rmse") * 1e3:.2f}',
                         f'{cv.default("thrust_tv"):.3g}', f'{cv.default("torque_tv"):.3g}',
                         f'{int(cv.stable.sum())}/{cv.knob.size}'] + tail)
    header = ['scenario', 'controller', 'default RMSE [mm]', 'default thrust TV [N/s]',
              'default torque TV [N m/s]', 'stable points', 'lam at target',
              'thrust TV at target [N/s]', 'torque TV at target [N m/s]']
    return header, rows


def write_csv(curves, path):
    """Every point: scenario, controller, knob, runs, diverged, rmse_mm, thrust_tv, torque_tv."""
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(['scenario', 'controller', 'knob', 'runs', 'diverged', 'rmse_mm',
                    'thrust_tv_n_per_s', 'torque_tv_nm_per_s'])
        for (s, c), cv in curves.items():
            for i in range(cv.knob.size):
                w.writerow([s, c, f'{cv.knob[i]:.6g}', cv.runs, int(cv.diverged[i]),
                            f'{cv.rmse[i] * 1e3:.6g}', f'{cv.thrust_tv[i]:.6g}',
                            f'{cv.torque_tv[i]:.6g}'])


def plot(curves, eq, path, scenarios=SCENARIOS, controllers=CONTROLLERS):
    """Two panels (RMSE vs thrust TV, RMSE vs torque TV), log-log; one curve per controller and
    scenario (colour: controller, line: scenario), default point starred, stable points only;
    dotted line: the reference's default RMSE per scenario."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    styles = ['--', '-', ':', '-.']
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5), sharey=True)
    for ax, key in zip(axes, TV_LABEL):
        for j, s in enumerate(scenarios):
            ls = styles[j % len(styles)]
            for i, c in enumerate(controllers):
                cv = curves[(s, c)]
                x = np.where(cv.stable, getattr(cv, key), np.nan)
                y = np.where(cv.stable, cv.rmse * 1e3, np.nan)
                ax.plot(x, y, ls, color=f'C{i}', marker='o', ms=3, lw=1.2, label=f'{c}, {s}')
                d = cv.default_index
                if cv.stable[d]:
                    ax.plot(x[d], y[d], '*', color=f'C{i}', ms=14, mec='k', mew=0.8)
            ax.axhline(eq[s]['target'] * 1e3, color='0.4', ls=ls, lw=0.7)
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xlabel(TV_LABEL[key])
        ax.grid(True, which='both', alpha=0.3)
    axes[0].set_ylabel('position RMSE [mm]')
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, ncol=len(scenarios) * 2, loc='lower center')
    fig.suptitle('accuracy-chattering front: each controller\'s robustness gain swept (knob '
                 'lam, star = default gains); grey lines: fntsmc_rbfnn\'s default RMSE; '
                 'unstable points left off', fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def section(curves, eq, wall, png, csv_name, scenarios=SCENARIOS,
            controllers=CONTROLLERS):
    """The markdown lines of the '## Accuracy–chattering front' section (``wall``: integration
    wall time [s]; ``png``, ``csv_name``: the figure's path and the CSV's file name next to it)."""
    text, _ = statement(curves, eq, scenarios, controllers)
    header, rows = equal_error_table(curves, eq, scenarios, controllers)
    runs = {s: curves[(s, controllers[0])].runs for s in scenarios}
    fam = '\n'.join(f'- {c}: {KNOB_TEXT[c]}; lam {curves[(scenarios[0], c)].knob[0]:.3g} to '
                    f'{curves[(scenarios[0], c)].knob[-1]:.3g} '
                    f'({curves[(scenarios[0], c)].knob.size} points)' for c in controllers)
    total = sum(cv.knob.size * cv.runs for cv in curves.values())
    return ['## Accuracy–chattering front', '',
            'Issue 11, item 5 (`quad_fntsmc.evaluation.front`). The table in "Chattering" '
            'compares fixed gains; here each controller\'s robustness gain is swept along one '
            'knob lam (lam = 1: the default gains, log-spaced, '
            f'{STEPS_PER_OCTAVE} points per octave, inside the validated gain ranges), and the '
            f'chattering is compared at the position RMSE {REFERENCE} reaches with its '
            'defaults:', '', fam, '',
            'Runs per point: ' + ', '.join(f'{s} {runs[s]}' for s in scenarios)
            + f' (noise seeds from the scenario\'s; a scenario without noise or turbulence is '
            f'deterministic and flies one); figures are the means over them, t >= 5 s. A point '
            f'with a diverged run is unstable and left off. {total} runs, integration wall '
            f'time {wall:.1f} s. "TV at target": the least total variation along the curve at '
            'which the RMSE is at most the target (points and interpolated crossings; '
            '`front.chattering_at`); all points in '
            f'[{csv_name}]({png.parent.name}/{csv_name}).', '',
            _md_table(header, rows, ['---', '---'] + ['---:'] * (len(header) - 2)), '',
            text, '',
            f'![accuracy-chattering front]({png.parent.name}/{png.name})', '']


def _md_table(header, rows, align):
    out = ['| ' + ' | '.join(header) + ' |', '|' + '|'.join(align) + '|']
    out += ['| ' + ' | '.join(str(c) for c in r) + ' |' for r in rows]
    return '\n'.join(out)
