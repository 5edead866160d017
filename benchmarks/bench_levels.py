#!/usr/bin/env python3
"""Tracking and speed of the lockstep node graph at every command level, per scenario.

Not a test: prints a markdown table. For each scenario of ``core.scenarios.SCENARIO_NAMES`` and
each level (``wrench``: the attitude node's torque into the plant's mixer; ``attitude``: the
position loop's setpoint into the sim backend's autopilot-like inner loop; ``rates``: the
attitude node's body rates into that inner loop's rate PID) it runs
``quad-fntsmc launch --lockstep --json --scenario S --level L`` in a subprocess, each graph in a
ROS domain of its own (LOCALHOST discovery; the domain is locked with the test suite's lock
files, so a concurrent test run never shares it), and reads the launcher's figures: position
RMSE and max error [mm] over t >= the scenario's metric_start, thrust total variation [N/s],
real-time factor (sim time / wall time of the captured run). The last column is the offline
``quad-fntsmc sim`` wrench figure (``core.sim.run``, the same scenario and duration).

The figures at ``attitude`` / ``rates`` come from the launcher's level-aware join
(``recording.build_log(..., level=cfg.level)``); a launcher that does not pass its level has no
samples there (``-``, note ``no samples``). The real-time factor depends on what else runs on
the machine: the header prints the load average before and after.

Usage: ``python benchmarks/bench_levels.py [--scenarios hover,helix] [--levels wrench,rates]
[--duration 8] [--controller fntsmc_rbfnn] [--json]``.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quad_fntsmc import launcher  # noqa: E402
from quad_fntsmc.domain import lock_domain_id  # noqa: E402
from quad_fntsmc.core.scenarios import SCENARIO_NAMES, get_scenario  # noqa: E402
from quad_fntsmc.graph import LEVELS  # noqa: E402

START_TIMEOUT_S = 180.0
"""Wall time a launch gets on top of its sim duration (start-up, numba cache, teardown)."""


def lock_domain():
    """(domain id, lock handle): a ROS domain held with the test suite's lock files while the
    handle is open; a graph measured in a domain another run uses would be disturbed by it."""
    return lock_domain_id(start=os.getpid() + int(time.monotonic() * 1000))


def launch(scenario, level, controller, duration_s):
    """The launcher's JSON result of one lockstep run (``error`` set when it failed)."""
    domain, handle = lock_domain()
    cmd = [sys.executable, '-m', 'quad_fntsmc.launcher', '--scenario', scenario, '--level', level,
           '--controller', controller, '--lockstep', '--json', '--quiet']
    if duration_s is not None:
        cmd += ['--duration', repr(float(duration_s))]
    env = dict(launcher.child_env(), ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    sim_s = duration_s if duration_s is not None else get_scenario(scenario).duration
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env,
                              timeout=START_TIMEOUT_S + 3.0 * sim_s)
    except subprocess.TimeoutExpired:
        return {'error': 'timed out'}
    finally:
        handle.close()
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    try:
        result = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        return {'error': f'exit {proc.returncode}, no JSON: {proc.stderr[-500:]}'}
    if proc.returncode != 0:
        unclean = [f'{n["name"]} {launcher.describe_exit(n["exit_code"])}'
                   for n in result.get('nodes', ()) if not launcher.stopped_cleanly(
                       n['exit_code'])]
        result.setdefault('error', f'exit code {proc.returncode}' +
                          (f' ({", ".join(unclean)})' if unclean else ''))
        result['stderr_tail'] = proc.stderr.splitlines()[-40:]
    return result


def offline(scenario, controller, duration_s):
    """Figures of ``quad-fntsmc sim`` (the offline simulator, level wrench)."""
    from quad_fntsmc.core import sim
    sc = get_scenario(scenario)
    if duration_s is not None:
        sc = sc.with_(duration=duration_s)
    return sim.run(sc, controller, log=False).metrics


def _mm(value):
    return '-' if value is None or not math.isfinite(value) else f'{value * 1e3:.2f}'


def _num(value, fmt):
    return '-' if value is None or not math.isfinite(value) else format(value, fmt)


def table(rows):
    """The markdown table of ``rows`` (dicts: scenario, level, launch result, offline)."""
    head = ('scenario', 'level', 'RMSE [mm]', 'max err [mm]', 'thrust TV [N/s]', 'RTF',
            'sim (wrench) RMSE [mm]', 'note')
    out = ['| ' + ' | '.join(head) + ' |', '|' + '|'.join('---' for _ in head) + '|']
    for r in rows:
        res, off = r['launch'], r['offline']
        note = res.get('error') or ('no samples' if not res.get('samples') else
                                    'diverged' if res.get('diverged') else '')
        out.append('| ' + ' | '.join((
            r['scenario'], r['level'], _mm(res.get('rmse_position_m')),
            _mm(res.get('max_position_error_m')), _num(res.get('thrust_tv_n_per_s'), '.3f'),
            _num(res.get('real_time_factor'), '.2f'), _mm(off['rmse_position_m']),
            note)) + ' |')
    return '\n'.join(out)


def _names(text, known, what):
    names = [n.strip() for n in text.split(',') if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown:
        msg = f'--{what}: unknown {unknown}; known: {", ".join(known)}'
        raise SystemExit(msg)
    return names


def main(argv=None):
    """Run every scenario x level, print the table (or JSON)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--scenarios', default=','.join(SCENARIO_NAMES),
                   help='comma-separated scenario names (default: all)')
    p.add_argument('--levels', default=','.join(LEVELS), help='comma-separated levels')
    p.add_argument('--duration', type=float, default=None,
                   help='sim time per run [s] (default: each scenario\'s)')
    p.add_argument('--controller', default='fntsmc_rbfnn')
    p.add_argument('--json', action='store_true', help='print the rows as one JSON object')
    args = p.parse_args(argv)
    scenarios = _names(args.scenarios, SCENARIO_NAMES, 'scenarios')
    levels = _names(args.levels, LEVELS, 'levels')
    load0 = os.getloadavg()[0]
    wall = time.monotonic()
    rows = []
    for scenario in scenarios:
        off = offline(scenario, args.controller, args.duration)
        for level in levels:
            res = launch(scenario, level, args.controller, args.duration)
            rows.append({'scenario': scenario, 'level': level, 'launch': res, 'offline': off})
            print(f'{scenario} {level}: rmse {_mm(res.get("rmse_position_m"))} mm, rtf '
                  f'{_num(res.get("real_time_factor"), ".2f")} {res.get("error") or ""}',
                  file=sys.stderr, flush=True)
            for line in res.get('stderr_tail', ()):
                print(f'    {line}', file=sys.stderr)
    if args.json:
        print(json.dumps(launcher._finite_or_none(rows), allow_nan=False))
        return 0
    sc = f'duration {args.duration:g} s' if args.duration else 'scenario durations'
    print(f'\nlockstep graph per level ({args.controller}; {sc}; {os.cpu_count()} CPUs, load '
          f'{load0:.1f} -> {os.getloadavg()[0]:.1f}; {time.monotonic() - wall:.0f} s wall)\n')
    print(table(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
