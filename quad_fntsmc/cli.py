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
    return parser


def main(argv=None):
    """Entry point of the ``quad-fntsmc`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ['launch']:
            return _launch(argv[1:])
        args = build_parser().parse_args(argv)
        return {'sim': _sim}[args.command](args)
    except QuadFntsmcError as exc:
        print(f'quad-fntsmc: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
