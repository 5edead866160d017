"""``quad-fntsmc``: offline simulation, the node-graph launcher, Monte Carlo, report, tuning."""

import argparse
import json
import sys

from quad_fntsmc.errors import QuadFntsmcError


def _sim(args):
    from quad_fntsmc.core.controllers import CONTROLLER_NAMES
    from quad_fntsmc.core.scenarios import SCENARIOS, get_scenario
    if args.list:
        print('scenarios:')
        for name, sc in SCENARIOS.items():
            print(f'  {name:16s} {sc.description}')
        print('controllers:', ', '.join(CONTROLLER_NAMES))
        return 0
    from quad_fntsmc.core import sim
    scenario = get_scenario(args.scenario)
    if args.duration is not None:
        scenario = scenario.with_(duration=args.duration)
    result = sim.run(scenario, args.controller, log=bool(args.plot), seed=args.seed)
    if args.plot:
        from quad_fntsmc.plotting import plot_flight
        plot_flight(result.log, args.plot, f'{args.scenario} - {args.controller}')
    if args.json:
        print(json.dumps(result.metrics))
    else:
        for key, value in result.metrics.items():
            print(f'{key:22s} {value}')
        if args.plot:
            print(f'{"plot":22s} {args.plot}')
    return 1 if result.metrics['diverged'] else 0


def _pct(text):
    """``'20'`` or ``'20%'`` -> 0.2."""
    return float(str(text).rstrip('%')) / 100.0


def _montecarlo(args):
    from quad_fntsmc.evaluation import montecarlo as mc
    vehicle = None
    if args.vehicle:
        from quad_fntsmc.evaluation.tune import load_vehicle
        vehicle = load_vehicle(args.vehicle)
    gains = None
    if args.gains:
        from quad_fntsmc.evaluation.tune import load_tuned_file
        name, g, _ = load_tuned_file(args.gains)
        gains = {name or 'fntsmc_rbfnn': g}
    names = mc.parse_controllers(args.controller)
    if not args.json:
        print('first call compiles the numba kernels (~10 s, cached afterwards)', file=sys.stderr)
    with _executor(args) as ex:
        res = mc.run_montecarlo(args.scenario, names, args.runs, args.seed, args.mass_error,
                                args.inertia_error, args.wind, gains, args.fail_rmse,
                                args.chunk, progress=not args.no_progress, vehicle=vehicle,
                                executor=ex)
    if args.plot:
        mc.plot_distributions(res, args.plot)
    if args.json:
        print(json.dumps(res.to_json()))
    else:
        d = res.samples.description()
        print(f"{d['scenario']}: {d['runs']} runs per controller, seed {d['seed']}, mass "
              f"+-{d['mass_error']:.0%}, inertia +-{d['inertia_error']:.0%}, wind <= "
              f"{d['wind_max_mps']:.2f} m/s (true mass {d['true_mass_kg'][0]:.3f}-"
              f"{d['true_mass_kg'][1]:.3f} kg, nominal {d['nominal_mass_kg']:g} kg); failed = "
              f"diverged or RMSE > {args.fail_rmse:g} m")
        print(mc.format_table(res))
        for name in res.controllers:
            w = res.wall_time_s[name]
            print(f'{name:14s} wall {w:6.1f} s  {res.vehicle_steps[name] / max(w, 1e-9):,.0f} '
                  f'vehicle-steps/s')
        if args.plot:
            print(f'plot: {args.plot}')
    return 0


def _executor(args):
    """The executor of ``--cluster`` (in-process without it); connects before any output."""
    from quad_fntsmc.evaluation import executor
    if args.cluster:
        print(f'connecting to --cluster {args.cluster} (timeout {args.cluster_timeout:g} s)',
              file=sys.stderr)
    return executor.connect(args.cluster, args.cluster_timeout)


def _report(args):
    from quad_fntsmc.evaluation import report
    with _executor(args) as ex:
        path = report.generate(args.out, args.runs, args.seed, args.tuned_runs, args.tuned,
                               args.vehicle, args.readme, progress=True,
                               range_runs=args.range_runs, executor=ex,
                               front_seeds=args.front_seeds)
    print(path)
    return 0


def _tune(args):
    from quad_fntsmc.evaluation import tune
    with _executor(args) as ex:
        return tune.main_cli(args, executor=ex)


def _add_cluster(p):
    p.add_argument('--cluster', metavar='SPEC',
                   help='fly the runs on Dask: tcp://HOST:8786 (a running `dask scheduler`) or '
                        'local:N (N local worker processes); needs the cluster extra '
                        '(docs/cluster.md)')
    p.add_argument('--cluster-timeout', type=float, default=10.0, metavar='S',
                   help='seconds to reach the scheduler and see a worker (default 10)')


def _warm(args):
    from quad_fntsmc.core import jitcache, warm
    from quad_fntsmc.core.controllers import CONTROLLER_NAMES
    names = CONTROLLER_NAMES if args.controller == 'all' else \
        tuple(n.strip() for n in args.controller.split(',') if n.strip())
    print(f'compiling the kernels into {jitcache.configure()} (loaded when already there)',
          file=sys.stderr)
    total = warm.warm(names, offline_sim=not args.no_sim, node_graph=not args.no_graph,
                      report=lambda line: print(line, file=sys.stderr))
    print(f'kernels ready after {total:.1f} s', file=sys.stderr)
    return 0


def _launch(argv):
    from quad_fntsmc import launcher
    return launcher.main(argv)


def build_parser():
    """The argument parser of every sub-command except ``launch`` (parsed by the launcher)."""
    parser = argparse.ArgumentParser(prog='quad-fntsmc', description=__doc__)
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('sim', help='fly one scenario in the offline simulator')
    p.add_argument('--scenario', default='helix_disturbed')
    p.add_argument('--controller', default='fntsmc_rbfnn')
    p.add_argument('--duration', type=float, default=None, help='override [s]')
    p.add_argument('--seed', type=int, default=None, help='noise/gust seed override')
    p.add_argument('--plot', metavar='FILE.png')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--list', action='store_true', help='list scenarios and controllers')
    sub.add_parser('launch', help='run the ROS 2 node graph (see quad-fntsmc launch --help)',
                   add_help=False)
    p = sub.add_parser('montecarlo', help='fly many sampled vehicles / winds, compare controllers')
    p.add_argument('--scenario', default='figure8_wind')
    p.add_argument('--controller', default='all', help='NAME[,NAME...] or all')
    p.add_argument('--runs', type=int, default=100)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--mass-error', type=_pct, default=10.0 / 100, metavar='PCT',
                   help='true mass x (1 + U(-PCT, PCT) %%) (default 10)')
    p.add_argument('--inertia-error', type=_pct, default=10.0 / 100, metavar='PCT',
                   help='true inertia x (1 + U(-PCT, PCT) %%) (default 10)')
    p.add_argument('--wind', type=float, default=None, metavar='MPS',
                   help='max mean wind speed (default: the scenario\'s)')
    p.add_argument('--fail-rmse', type=float, default=0.5, metavar='M',
                   help='a run with a larger position RMSE counts as failed (default 0.5 m)')
    p.add_argument('--vehicle', metavar='FILE.yaml', help='fly this vehicle (nominal model)')
    p.add_argument('--gains', metavar='FILE.yaml', help='tuned gains (quad-fntsmc tune output)')
    p.add_argument('--chunk', type=int, default=None,
                   help='vehicles per batch call (default 100 in-process; on a cluster sized to '
                        'its workers)')
    p.add_argument('--plot', metavar='FILE.png')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--no-progress', action='store_true')
    _add_cluster(p)
    p = sub.add_parser('warm', help='compile the kernels of sim and of the node graph into the '
                       'cache (scripts/setup.sh runs it)')
    p.add_argument('--controller', default='fntsmc_rbfnn', help='NAME[,NAME...] or all')
    p.add_argument('--no-sim', action='store_true', help='not the offline simulator\'s kernel')
    p.add_argument('--no-graph', action='store_true', help='not the node graph\'s kernels')
    p = sub.add_parser('report', help='regenerate docs/results.md and its figures')
    p.add_argument('--out', default='docs/results', help='figure folder; markdown = OUT.md')
    p.add_argument('--runs', type=int, default=1000, help='Monte Carlo runs (figure8_wind)')
    p.add_argument('--seed', type=int, default=2024)
    p.add_argument('--tuned-runs', type=int, default=100,
                   help='held-out runs per scenario for tuned vs default (0 = skip)')
    p.add_argument('--tuned', metavar='FILE.yaml', help='default config/tuned_0p5kg.yaml')
    p.add_argument('--vehicle', metavar='FILE.yaml', help='default config/vehicle_0p5kg.yaml')
    p.add_argument('--readme', metavar='README.md', help='default: the repository README.md')
    p.add_argument('--range-runs', type=int, default=300,
                   help='vehicles of the vehicle-range Monte Carlo (25 g - 5 kg)')
    p.add_argument('--front-seeds', type=int, default=5,
                   help='noise seeds per gain point of the accuracy-chattering front')
    _add_cluster(p)
    p = sub.add_parser('tune', help='search controller gains with the batched simulator')
    p.add_argument('--controller', default='fntsmc_rbfnn')
    p.add_argument('--scenarios', default='figure8_wind,helix_disturbed,step')
    p.add_argument('--budget', type=int, default=200, help='number of cost evaluations')
    p.add_argument('--samples', type=int, default=6, help='sampled runs per scenario')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--vehicle', metavar='FILE.yaml', help='VehicleParams fields (nominal model)')
    p.add_argument('--mass-error', type=_pct, default=10.0 / 100, metavar='PCT')
    p.add_argument('--inertia-error', type=_pct, default=10.0 / 100, metavar='PCT')
    p.add_argument('--wind', type=float, default=None, metavar='MPS')
    p.add_argument('--duration', type=float, default=None, help='override every scenario [s]')
    p.add_argument('--start', metavar='FILE.yaml', help='start from these gains')
    p.add_argument('--out', default='gains.yaml', help='ROS 2 params file to write')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--no-progress', action='store_true')
    _add_cluster(p)
    return parser


def main(argv=None):
    """Entry point of the ``quad-fntsmc`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ['launch']:
            return _launch(argv[1:])
        args = build_parser().parse_args(argv)
        return {'sim': _sim, 'montecarlo': _montecarlo, 'report': _report,
                'tune': _tune, 'warm': _warm}[args.command](args)
    except QuadFntsmcError as exc:
        print(f'quad-fntsmc: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
