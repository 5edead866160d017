"""``quad-fntsmc report``: regenerate docs/results.md and its figures from one command.

Sections: every controller x scenario (nominal runs of the named scenarios), the Monte Carlo
distributions on figure8_wind (all controllers, paired samples), the position network's estimate
against the true lumped disturbance, the finite-time convergence picture (double integrator,
FNTSMC against a linear sliding surface with the same reaching law), control signals showing
chattering, the accuracy-chattering front (every controller's robustness gain swept on
helix_disturbed and helix_noise, chattering compared at equal error; ``evaluation.front``), a
pointer to the hand-written docs/mixer.md, and tuned vs default gains for the 0.5 kg vehicle
(when config/tuned_0p5kg.yaml and config/vehicle_0p5kg.yaml exist; evaluated on Monte Carlo
seeds not used in tuning).

If README.md contains ``<!-- results:begin -->`` and ``<!-- results:end -->`` the text between
them is replaced by the headline tables (nothing else in the README is touched).
"""

import platform
import time
from pathlib import Path

import numpy as np

from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import CONTROLLER_NAMES, load_default_gains
from quad_fntsmc.core.manifold import (kappa, reaching_time_bound, sliding_time, theta,
                                       theta_prime)
from quad_fntsmc.core.mathutil import sig
from quad_fntsmc.core.scenarios import SCENARIO_NAMES, get_scenario
from quad_fntsmc.evaluation import front as fr
from quad_fntsmc.evaluation import montecarlo as mc
from quad_fntsmc.evaluation import tune as tn
from quad_fntsmc.evaluation import vehicle_range as vr

REPO = Path(__file__).resolve().parents[2]
README_BEGIN = '<!-- results:begin -->'
README_END = '<!-- results:end -->'
MC_SCENARIO = 'figure8_wind'
MC_SEED = 2024
TUNED_EVAL_SEED = 777
"""Monte Carlo seed of the tuned-vs-default evaluation (tuning uses seeds 0, 1000, 2000...)."""
SECTIONS = ('## Controller x scenario', '## Monte Carlo', '## Mixer at full throttle',
            '## Vehicle range', '## Network estimate', '## Finite-time convergence',
            '## Chattering', '## Accuracy–chattering front', '## Tuned gains')
MIXER_DOC = 'mixer.md'
"""The hand-written mixer page next to the results page (docs/mixer.md)."""
RANGE_SEED = 12
"""Seed of the vehicle-range Monte Carlo (``evaluation.vehicle_range``)."""


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _md_table(header, rows, align=None):
    align = align or ['---'] + ['---:'] * (len(header) - 1)
    out = ['| ' + ' | '.join(header) + ' |', '|' + '|'.join(align) + '|']
    out += ['| ' + ' | '.join(str(c) for c in r) + ' |' for r in rows]
    return '\n'.join(out)


# ---------------------------------------------------------------------------------------------
def scenario_matrix(duration=None):
    """``{(controller, scenario): metrics}`` of the nominal run of every scenario."""
    out = {}
    for s in SCENARIO_NAMES:
        sc = get_scenario(s)
        if duration is not None and duration < sc.duration:
            sc = sc.with_(duration=duration, metric_start=min(sc.metric_start, 0.5 * duration))
        for c in CONTROLLER_NAMES:
            out[(c, s)] = sim.run(sc, c, log=False).metrics
    return out


def matrix_tables(matrix):
    """Markdown: position RMSE [mm] and torque TV [N m/s] per scenario (rows) x controller."""
    def cell(m, key, scale, fmt):
        if m['diverged']:
            return 'diverged'
        return fmt.format(m[key] * scale)
    head = ['scenario'] + list(CONTROLLER_NAMES)
    rmse = [[s] + [cell(matrix[(c, s)], 'rmse_position_m', 1e3, '{:.1f}')
                   for c in CONTROLLER_NAMES] for s in SCENARIO_NAMES]
    tv = [[s] + [cell(matrix[(c, s)], 'torque_tv_nm_per_s', 1.0, '{:.3f}')
                 for c in CONTROLLER_NAMES] for s in SCENARIO_NAMES]
    best = []
    for s in SCENARIO_NAMES:
        vals = {c: matrix[(c, s)]['rmse_position_m'] for c in CONTROLLER_NAMES
                if not matrix[(c, s)]['diverged']}
        best.append(min(vals, key=vals.get) if vals else '-')
    for r, b in zip(rmse, best):
        r[1 + CONTROLLER_NAMES.index(b)] = f'**{r[1 + CONTROLLER_NAMES.index(b)]}**'
    return _md_table(head, rmse), _md_table(head, tv)


# ---------------------------------------------------------------------------------------------
def network_figure(path):
    """Position network estimate vs the true lumped disturbance on helix_disturbed; returns
    per-axis RMS estimation error [m/s^2] and correlation over t in [15, 29] s."""
    res = sim.run(get_scenario('helix_disturbed'), 'fntsmc_rbfnn')
    log = res.log
    t = log['t']
    k = np.ones(25) / 25
    true = np.nan_to_num(log['disturbance_position'])
    true_s = np.column_stack([np.convolve(true[:, i], k, mode='same') for i in range(3)])
    est = log['fhat_position']
    sel = (t > 15.0) & (t < 29.0)
    err = np.sqrt(np.mean((est[sel] - true_s[sel]) ** 2, axis=0))
    corr = [float(np.corrcoef(est[sel, i], true_s[sel, i])[0, 1]) for i in range(3)]
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, true_s[:, i], 'k', lw=0.8, alpha=0.6, label='true (50 ms mean)')
        ax.plot(t, est[:, i], f'C{i}', lw=1.4, label='network estimate')
        ax.set_ylabel(f'{"xyz"[i]} [m/s^2]')
        ax.grid(True, alpha=0.3)
        ax.axvline(10.0, color='r', lw=0.6, ls='--')
    axes[0].legend(loc='upper left', fontsize=8)
    axes[0].set_title('helix_disturbed, fntsmc_rbfnn: lumped position disturbance '
                      '(measured acceleration - u_p) and its RBFNN estimate; disturbance on at '
                      '10 s', fontsize=9)
    axes[-1].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return res.metrics, err, corr


# ---------------------------------------------------------------------------------------------
def double_integrator(surface, e0=1.0, ed0=0.0, alpha=5 / 7, beta=1.5, sigma=0.05, k1=2.0,
                      k2=1.0, rho=0.5, duration=8.0, dt=1e-4):
    """Error of e_ddot = u under a sliding-mode law with reaching s_dot = -k1 s - k2 s^[rho].

    ``surface='fntsmc'``: s = e_dot + beta theta(e) (core.manifold), u = -beta theta'(e) e_dot
    - k1 s - k2 s^[rho]; ``'linear'``: s = e_dot + beta e, u = -beta e_dot - k1 s - k2 s^[rho].
    RK4 with step dt; returns (t, |e|).
    """
    def f(x):
        e, ed = x
        if surface == 'fntsmc':
            s = ed + beta * theta(e, alpha, sigma)
            u = -beta * theta_prime(e, alpha, sigma) * ed
        else:
            s = ed + beta * e
            u = -beta * ed
        u += -k1 * s - k2 * sig(s, rho)
        return np.array([ed, u])
    n = int(round(duration / dt))
    x = np.array([e0, ed0], dtype=float)
    out = np.empty(n + 1)
    out[0] = abs(e0)
    for i in range(n):
        a = f(x)
        b = f(x + 0.5 * dt * a)
        c = f(x + 0.5 * dt * b)
        d = f(x + dt * c)
        x = x + dt / 6.0 * (a + 2 * b + 2 * c + d)
        out[i + 1] = abs(x[0])
    return np.arange(n + 1) * dt, out


def finite_time_figure(path, duration=8.0, dt=1e-4):
    """Double-integrator picture (log |e| vs t); returns rows (name, t to 1e-2, 1e-4, 1e-6)."""
    g = load_default_gains('fntsmc')['position']['fntsmc']
    al, be, sg = float(g['alpha'][0]), float(g['beta'][0]), float(g['sigma'][0])
    k1, k2, rho = float(g['k1'][0]), float(g['k2'][0]), float(g['rho'][0])
    cases = [('linear surface s = e_dot + beta e', 'linear', sg),
             (f'FNTSMC, sigma = {sg:g} (default)', 'fntsmc', sg),
             ('FNTSMC, sigma = 1e-4', 'fntsmc', 1e-4)]
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 5))
    rows = []
    for i, (label, kind, sigma) in enumerate(cases):
        t, e = double_integrator(kind, alpha=al, beta=be, sigma=sigma, k1=k1, k2=k2, rho=rho,
                                 duration=duration, dt=dt)
        ax.semilogy(t, np.maximum(e, 1e-12), f'C{i}', lw=1.5, label=label)

        def first(level):
            idx = np.nonzero(e < level)[0]
            return f'{t[idx[0]]:.2f}' if idx.size else f'> {duration:g}'
        rows.append((label, first(1e-2), first(1e-4), first(1e-6)))
    # finite-time bound of the FNTSMC (reaching from s0 = beta theta(e0), then sliding to sigma)
    s0 = be * theta(1.0, al, 1e-4)
    bound = reaching_time_bound(s0, k1, k2, rho) + sliding_time(1.0, al, be, 1e-4)
    ax.axvline(bound, color='C2', ls=':', lw=1)
    ax.text(bound, 1e-11, f' bound {bound:.2f} s\n (reach + slide to sigma)', color='C2',
            fontsize=8)
    k1p, _ = kappa(al, sg)
    ax.set_title(f'double integrator e_ddot = u from e = 1, same reaching law (k1 = {k1:g}, '
                 f'k2 = {k2:g}, rho = {rho:g}), beta = {be:g}, alpha = {al:.3f}\n'
                 f'inside the sigma band the FNTSMC slides exponentially at beta kappa1 = '
                 f'{be * k1p:.2f} 1/s', fontsize=9)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('|e| [m]')
    ax.set_ylim(1e-12, 3)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return rows, bound


# ---------------------------------------------------------------------------------------------
def chattering_figure(path, scenario='helix_noise', window=(20.0, 21.0)):
    """Thrust and roll torque of every controller on ``scenario`` over ``window``; returns
    ``{controller: (thrust TV, torque TV)}``."""
    sc = get_scenario(scenario)
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    tv = {}
    for i, c in enumerate(CONTROLLER_NAMES):
        res = sim.run(sc, c)
        t = res.log['t']
        sel = (t >= window[0]) & (t <= window[1])
        axes[0].plot(t[sel], res.log['thrust'][sel], f'C{i}', lw=1, label=c)
        axes[1].plot(t[sel], res.log['torque'][sel, 0], f'C{i}', lw=1, label=c)
        tv[c] = (res.metrics['thrust_tv_n_per_s'], res.metrics['torque_tv_nm_per_s'])
    axes[0].set_ylabel('thrust [N]')
    axes[1].set_ylabel('roll torque [N m]')
    axes[1].set_xlabel('t [s]')
    axes[0].set_title(f'{scenario}: control signals ({sc.control_rate_hz:g} Hz, sensor noise); '
                      'total variation per second in the legend table', fontsize=9)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return tv


# ---------------------------------------------------------------------------------------------
def tuned_comparison(tuned_path, vehicle_path, runs, seed=TUNED_EVAL_SEED, plot=None,
                     executor=None):
    """Default vs tuned gains on the tuning scenarios for the file's vehicle (held-out seeds).

    Returns ``(rows, header_info)`` or None if a file is missing; ``executor``: where the runs
    fly (None: in-process; ``evaluation.executor``).
    """
    tuned_path, vehicle_path = Path(tuned_path), Path(vehicle_path)
    if not (tuned_path.is_file() and vehicle_path.is_file()):
        return None
    controller, gains, _ = tn.load_tuned_file(tuned_path)
    controller = controller or 'fntsmc_rbfnn'
    vehicle = tn.load_vehicle(vehicle_path)
    scen = list(tn.DEFAULT_SCENARIOS)
    text = tuned_path.read_text(encoding='utf-8')
    for line in text.splitlines():
        if line.startswith('# scenarios:'):
            scen = [s.strip() for s in line.split(':', 1)[1].split(',') if s.strip()]
    rows = []
    results = {}
    for s in scen:
        res = mc.run_montecarlo(s, [controller], runs, seed, vehicle=vehicle,
                                gains={controller: None}, executor=executor)
        res_t = mc.run_montecarlo(s, [controller], runs, seed, vehicle=vehicle,
                                  gains={controller: gains}, executor=executor)
        results[s] = (res, res_t)
        for label, r in (('default', res), ('tuned', res_t)):
            sm = r.summary[controller]
            rows.append([s, label, f'{sm["rmse_median_m"] * 1e3:.1f}',
                         f'{sm["rmse_p95_m"] * 1e3:.1f}', f'{sm["rmse_max_m"] * 1e3:.1f}',
                         f'{sm["failure_rate"]:.1%}', f'{sm["thrust_tv_median_n_per_s"]:.2f}',
                         f'{sm["torque_tv_median_nm_per_s"]:.3f}'])
    if plot is not None:
        plt = _pyplot()
        fig, ax = plt.subplots(figsize=(10, 4.5))
        data, labels = [], []
        for s, (a, b) in results.items():
            for lab, r in (('default', a), ('tuned', b)):
                v = np.array([m['rmse_position_m'] for m in r.metrics[controller]
                              if not m['diverged']])
                data.append(v if v.size else np.array([np.nan]))
                labels.append(f'{s}\n{lab}')
        ax.boxplot(data, whis=(5, 95), flierprops={'markersize': 2, 'alpha': 0.4})
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        ax.set_yscale('log')
        ax.set_ylabel('position RMSE [m]')
        ax.set_title(f'{controller} on a {vehicle.mass:g} kg vehicle: default vs tuned gains, '
                     f'{runs} held-out runs per scenario (seed {seed})', fontsize=9)
        ax.grid(True, which='both', axis='y', alpha=0.3)
        fig.tight_layout()
        fig.savefig(plot, dpi=110)
        plt.close(fig)
    header = ['scenario', 'gains', 'RMSE median [mm]', 'p95 [mm]', 'worst [mm]', 'failed',
              'thrust TV [N/s]', 'torque TV [N m/s]']
    return {'controller': controller, 'vehicle': vehicle, 'gains': gains, 'rows': rows,
            'header': header, 'scenarios': scen, 'runs': runs, 'seed': seed}


# ---------------------------------------------------------------------------------------------
def replace_readme(readme, text):
    """Replace the text between the results markers of ``readme``; False if absent."""
    readme = Path(readme)
    if not readme.is_file():
        return False
    src = readme.read_text(encoding='utf-8')
    a, b = src.find(README_BEGIN), src.find(README_END)
    if a < 0 or b < a:
        return False
    new = src[:a + len(README_BEGIN)] + '\n' + text.strip() + '\n' + src[b:]
    if new != src:
        readme.write_text(new, encoding='utf-8')
    return True


def generate(out='docs/results', runs=1000, seed=MC_SEED, tuned_runs=100,
             tuned=None, vehicle=None, readme=None, duration=None, progress=True,
             finite_dt=1e-4, range_runs=300, executor=None, front_seeds=fr.DEFAULT_SEEDS):
    """Write ``<out>.md`` and the PNGs in ``out/``; returns the markdown path.

    ``runs``: Monte Carlo runs on figure8_wind per controller; ``tuned_runs``: held-out runs
    per scenario of the tuned-vs-default section (0 skips it); ``tuned``/``vehicle``: the tuned
    params file and vehicle file (default config/tuned_0p5kg.yaml, config/vehicle_0p5kg.yaml);
    ``readme``: README to update between the markers (default the repository's README.md);
    ``duration``: shorten every nominal scenario run (tests); ``range_runs``: samples of the
    vehicle-range Monte Carlo (``evaluation.vehicle_range``), each flown by fntsmc_rbfnn, pid
    and se3; ``executor``: where the Monte Carlo and vehicle-range runs fly (None: in-process;
    ``evaluation.executor``, e.g. a Dask cluster); ``front_seeds``: noise seeds per point of the
    accuracy-chattering front (``evaluation.front``; its runs also go to ``executor``).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md_path = out.parent / f'{out.name}.md'
    rel = out.name
    t_start = time.perf_counter()

    def note(msg):
        if progress:
            print(f'[report] {msg} ({time.perf_counter() - t_start:.0f} s)', flush=True)

    parts = ['# Results', '',
             'Generated by `quad-fntsmc report` (quad_fntsmc/evaluation/report.py); do not edit '
             'by hand. Every number below comes from the offline simulator (1 kHz RK4 physics, '
             'controllers at the scenario rates, `quad_fntsmc.core.sim`).',
             f'Command: `quad-fntsmc report --out {out} --runs {runs} --seed {seed} '
             f'--tuned-runs {tuned_runs} --range-runs {range_runs}'
             + (f' --front-seeds {front_seeds}' if front_seeds != fr.DEFAULT_SEEDS else '')
             + '`.', '']

    note('controller x scenario')
    matrix = scenario_matrix(duration)
    t_rmse, t_tv = matrix_tables(matrix)
    parts += ['## Controller x scenario', '',
              'Nominal run of each named scenario (`quad-fntsmc sim --list`), figures over '
              't >= 5 s. Position RMSE [mm] (best per row in bold):', '', t_rmse, '',
              'Torque total variation [N m/s] (chattering; sum over the three axes):', '',
              t_tv, '']

    note(f'Monte Carlo {MC_SCENARIO} x {runs}')
    res = mc.run_montecarlo(MC_SCENARIO, list(CONTROLLER_NAMES), runs, seed, progress=progress,
                            executor=executor)
    mc_png = out / f'mc_{MC_SCENARIO}.png'
    mc.plot_distributions(res, mc_png)
    sm = res.samples.description()
    wall = sum(res.wall_time_s.values())
    steps = sum(res.vehicle_steps.values())
    mc_table = mc.format_table(res, markdown=True)
    parts += ['## Monte Carlo', '',
              f'`quad-fntsmc montecarlo --scenario {MC_SCENARIO} --controller '
              f'{",".join(CONTROLLER_NAMES)} --runs {runs} --seed {seed}`: {runs} runs per '
              f'controller, the same samples for every controller (paired). Per run: true mass '
              f'and inertia x (1 + U(+-{res.samples.mass_error:.0%})) and '
              f'(1 + U(+-{res.samples.inertia_error:.0%})) around the scenario\'s true vehicle '
              f'({res.samples.scenario.vehicle.mass:g} kg, 30 % above the controller\'s '
              f'{sm["nominal_mass_kg"]:g} kg model; sampled true mass '
              f'{sm["true_mass_kg"][0]:.3f}-{sm["true_mass_kg"][1]:.3f} kg), mean wind of '
              f'random horizontal direction and speed U(0, {res.samples.wind_max:.2f}) m/s, '
              f'turbulence rms max(1, 0.25 x speed) m/s, own turbulence and noise seeds. '
              f'A run fails if it diverges or its RMSE exceeds {mc.FAIL_RMSE_M:g} m; RMSE '
              f'statistics are over runs that did not diverge.', '', mc_table, '',
              f'![Monte Carlo distributions]({rel}/{mc_png.name})', '',
              f'Integration wall time {wall:.1f} s for {steps:.3g} vehicle-steps '
              f'({steps / max(wall, 1e-9):.3g} vehicle-steps/s over all controllers; 2-core '
              f'machine shared with other jobs, so pessimistic).', '']

    parts += ['## Mixer at full throttle', '',
              'The mixer\'s yaw margin and thrust floor at the top of the rotor range (issue 10, '
              'item 7: climb-and-yaw figures and the figure8_wind Monte Carlo per variant) are '
              f'on a hand-written page, [{MIXER_DOC}]({MIXER_DOC}).', '']

    note(f'vehicle range x {range_runs}')
    range_rows = vr.fly(vr.sample_range(range_runs, RANGE_SEED), executor=executor)
    range_png = out / 'vehicle_range.png'
    vr.plot(range_rows, range_png)
    range_table = vr.format_table(vr.summarise(range_rows))
    parts += ['## Vehicle range', '',
              f'{range_runs} vehicles (`quad_fntsmc.evaluation.vehicle_range`, seed '
              f'{RANGE_SEED}): mass log-uniform {vr.MASS_KG[0]:g}-{vr.MASS_KG[1]:g} kg, rotor '
              f'time constant {1e3 * vr.TAU_S[0]:g}-{1e3 * vr.TAU_S[1]:g} ms, thrust-to-weight '
              f'{vr.TWR[0]:g}-{vr.TWR[1]:g}, control at {", ".join(f"{r:g}" for r in vr.RATES_HZ)} '
              f'Hz, every other one mismatched (true mass and inertia x U(1 +- '
              f'{vr.MISMATCH:g})). Each flies figure8 at 0.8 rad/s x sqrt(r_p) with every '
              "controller's default gains, scheduled from its nominal vehicle and rate "
              '(docs/scheduling.md); no gains per class. Classes by nominal mass: micro < 0.1 kg, '
              'small < 1 kg, medium < 3 kg, heavy up to 5 kg. RMSE statistics over the runs '
              'that did not diverge.', '', range_table, '',
              f'![vehicle range]({rel}/{range_png.name})', '']

    note('network estimate')
    net_png = out / 'network_estimate.png'
    net_m, err, corr = network_figure(net_png)
    parts += ['## Network estimate', '',
              'helix_disturbed (controller model 10 % light, drag, algorithm.md 6.2 force and '
              'torque disturbances from t = 10 s), fntsmc_rbfnn. Over t in [15, 29] s the '
              'position network\'s estimate differs from the true lumped term (measured '
              'acceleration - u_p, 50 ms mean) by '
              + ', '.join(f'{"xyz"[i]} {err[i]:.3f}' for i in range(3))
              + ' m/s^2 rms, correlation '
              + ', '.join(f'{c:.3f}' for c in corr)
              + f'; position RMSE {net_m["rmse_position_m"] * 1e3:.1f} mm.', '',
              f'![network estimate]({rel}/{net_png.name})', '']

    note('finite-time picture')
    ft_png = out / 'finite_time.png'
    ft_rows, bound = finite_time_figure(ft_png, dt=finite_dt)
    parts += ['## Finite-time convergence', '',
              'Double integrator e_ddot = u from e = 1 m at rest, default position gains, the '
              'same reaching law s_dot = -k1 s - k2 s^[rho] for both surfaces '
              '(`core.manifold.theta`, `theta_prime`). The linear surface converges '
              'exponentially (straight line on the log scale); the terminal surface bends down '
              '(finite time) until the C1 patch band |e| < sigma, where it continues '
              f'exponentially. Bound for sigma -> 0: {bound:.2f} s '
              '(`reaching_time_bound` + `sliding_time`). Time [s] to reach |e| below:', '',
              _md_table(['law', '1e-2 m', '1e-4 m', '1e-6 m'], ft_rows), '',
              f'![finite-time convergence]({rel}/{ft_png.name})', '']

    note('chattering')
    ch_png = out / 'chattering.png'
    tv = chattering_figure(ch_png)
    parts += ['## Chattering', '',
              'helix_noise (sensor noise, 250 Hz control): thrust and roll torque over one '
              'second, and the total variation per second of the whole flight (t >= 5 s):', '',
              _md_table(['controller', 'thrust TV [N/s]', 'torque TV [N m/s]'],
                        [[c, f'{a:.2f}', f'{b:.3f}'] for c, (a, b) in tv.items()]), '',
              f'![control signals]({rel}/{ch_png.name})', '']

    note(f'accuracy-chattering front x {front_seeds} seeds')
    curves, front_wall = fr.sweep(seeds=front_seeds, duration=duration, executor=executor)
    eq = fr.equal_error(curves)
    front_png = out / 'front.png'
    fr.plot(curves, eq, front_png)
    fr.write_csv(curves, out / 'front.csv')
    parts += fr.section(curves, eq, front_wall, front_png, 'front.csv')
    front_text, _ = fr.statement(curves, eq)

    tuned = Path(tuned) if tuned else REPO / 'config' / 'tuned_0p5kg.yaml'
    vehicle = Path(vehicle) if vehicle else REPO / 'config' / 'vehicle_0p5kg.yaml'
    tc = None
    if tuned_runs > 0:
        note('tuned vs default')
        tc = tuned_comparison(tuned, vehicle, tuned_runs, plot=out / 'tuned_vs_default.png',
                              executor=executor)
    parts += ['## Tuned gains', '']
    if tc is None:
        parts += [f'(skipped: {tuned.name} / {vehicle.name} not found or --tuned-runs 0)', '']
    else:
        v = tc['vehicle']
        parts += [f'{tc["controller"]} on a {v.mass:g} kg vehicle (inertia '
                  f'{", ".join(f"{x:g}" for x in v.inertia)} kg m^2, T/W '
                  f'{v.thrust_to_weight:.2f}; `{_rel(vehicle)}`), gains from `{_rel(tuned)}` '
                  f'(`quad-fntsmc tune`, see its header). Evaluated on {tc["runs"]} Monte Carlo '
                  f'runs per scenario with seed {tc["seed"]}, which tuning never saw; each '
                  f'scenario keeps its true/nominal mismatch (e.g. +30 % in figure8_wind).', '',
                  _md_table(tc['header'], tc['rows'], ['---', '---'] + ['---:'] * 6), '',
                  f'![tuned vs default]({rel}/tuned_vs_default.png)', '']
    parts += ['---', f'Generated in {time.perf_counter() - t_start:.0f} s on '
              f'{platform.machine()} ({platform.python_version()}); wall times depend on the '
              'machine and its load.', '']
    md = '\n'.join(parts)
    md_path.write_text(md, encoding='utf-8')
    readme = Path(readme) if readme else REPO / 'README.md'
    head = ['Position RMSE [mm], nominal scenarios (from `quad-fntsmc report`, '
            'docs/results.md):', '', t_rmse, '',
            f'Monte Carlo, {MC_SCENARIO}, {runs} paired runs per controller:', '', mc_table,
            '', f'Vehicle range, {range_runs} vehicles of 25 g to 5 kg (docs/results.md, '
            '"Vehicle range"; default gains, scheduled):', '', range_table, '',
            'Accuracy–chattering front (docs/results.md, "Accuracy–chattering front"; '
            'chattering at equal error): ' + front_text.split('\n\n')[-1]]
    replace_readme(readme, '\n'.join(head))
    note(f'wrote {md_path}')
    return md_path


def _rel(path):
    path = Path(path).resolve()
    try:
        return path.relative_to(REPO)
    except ValueError:
        return path
