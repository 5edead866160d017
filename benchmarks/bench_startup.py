#!/usr/bin/env python3
"""Start-up cost of the commands on an empty and on a warm numba cache (issue 11, cold start).

Every figure is one fresh subprocess with its own temporary, empty ``XDG_CACHE_HOME`` (the
kernel cache lives under it, ``core/jitcache.py``; ``NUMBA_CACHE_DIR`` is unset for the
children):

- ``sim``: ``quad-fntsmc sim --scenario hover --controller fntsmc_rbfnn --json``: wall time to
  its JSON line, cold (empty cache) then warm (the same cache again);
- ``launch``: ``quad-fntsmc launch --scenario S --duration D --lockstep --json --quiet`` (the
  quick start's flight, ``helix_disturbed``, shortened to D = 6 s of sim time; the four nodes;
  own ``ROS_DOMAIN_ID``): wall time to its JSON result and the launcher's "first plant message
  after" figure (from the nodes' start, after the launcher's own warm step), cold (empty
  cache) then warm;
- ``split``: with ``--warm-repeat N``, the warm ``sim`` N times more (median and range) and,
  in one process on that cache, the CPU time of each stage of a warm ``sim.run``;
- ``--where``: where a cold ``sim`` spends its CPU: each compiled function's CPU time,
  callees included (numba's event API, ``numba.core.event``), then the same ``sim`` run
  interpreted (``NUMBA_DISABLE_JIT=1``: no compilation, the same kernels in Python);
- ``warm``: a fresh empty cache, the warm step of ``scripts/setup.sh`` (``quad-fntsmc warm``;
  a checkout without it: the ``sim.run`` line setup.sh ran before), then ``launch`` and ``sim``
  on that cache (what the quick start's flight pays after setup).

Not a test: prints the figures, the CPU time of each run (the process and its children: less
sensitive to other load than the wall time) and the load average before each run (the machine
may be shared). Usage: ``python benchmarks/bench_startup.py [--root CHECKOUT] [--repeat N]
[--skip-launch] [--scenario S] [--duration S]``; ``--root`` measures another checkout of the
package (e.g. an older commit, for before/after) with the same interpreter.
"""

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIM = ['sim', '--scenario', 'hover', '--controller', 'fntsmc_rbfnn', '--json']
SPLIT = '''
import time
T = time.process_time
t0 = T()
import numpy, numba
t1 = T()
from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import make_controller
from quad_fntsmc.core.scenarios import get_scenario
t2 = T()
sc = get_scenario('hover')
make_controller('fntsmc_rbfnn', sc.controller_vehicle, None, sc.control_rate_hz,
                sc.position_rate_hz)
t3 = T()
sim.run(sc, 'fntsmc_rbfnn', log=False)
t4 = T()
print(f'numpy+numba {t1 - t0:.2f} | core imports {t2 - t1:.2f} | first controller (numba '
      f'registries, gains) {t3 - t2:.2f} | sim.run (kernel from the cache, flight) '
      f'{t4 - t3:.2f} | total {t4 - t0:.2f} CPU s')
'''
PROFILE = '''
import sys, time
from numba.core import event
incl, start = [], {}


class Compiles(event.Listener):
    def on_start(self, ev):
        start[id(ev.data['dispatcher']), str(ev.data['args'])] = time.process_time()

    def on_end(self, ev):
        f = ev.data['dispatcher'].py_func
        t = time.process_time() - start.pop((id(ev.data['dispatcher']), str(ev.data['args'])))
        incl.append((t, f'{f.__module__}.{f.__qualname__}'))


event.register('numba:compile', Compiles())
from quad_fntsmc import cli
t0 = time.process_time()
with open('/dev/null', 'w') as out:
    sys.stdout, keep = out, sys.stdout
    cli.main(sys.argv[1:])
    sys.stdout = keep
print(f'{len(incl)} functions compiled, {time.process_time() - t0:.1f} CPU s in the command',
      file=sys.stderr)
for t, name in sorted(incl, reverse=True)[:14]:
    print(f'{t:6.2f} s  {name}', file=sys.stderr)
'''
OLD_WARM = ("from quad_fntsmc.core import sim, scenarios; sim.run(scenarios.get_scenario("
            "'hover').with_(duration=6.0), 'fntsmc_rbfnn', log=False)")


def _env(root, cache):
    env = {k: v for k, v in os.environ.items() if k != 'NUMBA_CACHE_DIR'}
    env['XDG_CACHE_HOME'] = cache
    env['PYTHONPATH'] = str(root)
    env['ROS_DOMAIN_ID'] = str(os.getpid() % 100 + 101)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def _load():
    return '/'.join(f'{v:.2f}' for v in os.getloadavg())


def _run(root, cache, argv, label):
    """Run ``python argv`` in ``root``; returns (wall s to the JSON line or exit, wall s to the
    exit, CPU s of the process and its children, stderr, load average before)."""
    load = _load()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *argv], cwd=root, env=_env(root, cache),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_json = None
    for line in proc.stdout:
        if line.lstrip().startswith('{') and t_json is None:
            t_json = time.perf_counter() - t0
    err = proc.stderr.read()
    rc = proc.wait()
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
    if rc != 0:
        print(f'  {label}: exit {rc}\n{err[-2000:]}', file=sys.stderr)
    return (t_json if t_json is not None else wall), wall, cpu, err, load


def _split(root, cache):
    proc = subprocess.run([sys.executable, '-c', SPLIT], cwd=root, env=_env(root, cache),
                          capture_output=True, text=True)
    return proc.stdout.strip() or proc.stderr[-500:]


def _has_warm(root, cache):
    proc = subprocess.run([sys.executable, '-m', 'quad_fntsmc.cli', 'warm', '--help'],
                          cwd=root, env=_env(root, cache), capture_output=True)
    return proc.returncode == 0


def _first_plant(err):
    m = re.search(r'first plant message after ([0-9.]+) s', err)
    return f'{float(m.group(1)):.1f} s' if m else '-'


def _row(what, res, extra='-'):
    t_json, wall, cpu, _err, load = res
    print(f'| {what:34s} | {t_json:7.2f} s | {wall:7.2f} s | {cpu:7.2f} s | {extra:>10s} | '
          f'{load:16s} |', flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=str(ROOT), help='checkout to measure (default: this one)')
    p.add_argument('--repeat', type=int, default=1)
    p.add_argument('--skip-launch', action='store_true')
    p.add_argument('--where', action='store_true', help='only the --where figures')
    p.add_argument('--warm-repeat', type=int, default=0, metavar='N',
                   help='N more warm sims (median, range) and a step-by-step CPU split')
    p.add_argument('--scenario', default='helix_disturbed', help='launch: the scenario')
    p.add_argument('--duration', type=float, default=6.0, help='launch: sim seconds (> 5)')
    args = p.parse_args(argv)
    root = Path(args.root).resolve()
    sim = ['-m', 'quad_fntsmc.cli', *SIM]
    launch = ['-m', 'quad_fntsmc.cli', 'launch', '--scenario', args.scenario, '--duration',
              str(args.duration), '--lockstep', '--json', '--quiet']
    print(f'root {root}, python {sys.executable}, {os.cpu_count()} cpus')
    if args.where:
        with tempfile.TemporaryDirectory(prefix='bench_startup_') as cache:
            res = _run(root, cache, ['-c', PROFILE, *SIM], 'profile')
            print(f'cold sim, load {res[4]}:\n{res[3] or "(no output)"}')
        with tempfile.TemporaryDirectory(prefix='bench_startup_') as cache:
            os.environ['NUMBA_DISABLE_JIT'] = '1'
            try:
                res = _run(root, cache, sim, 'interpreted')
            finally:
                del os.environ['NUMBA_DISABLE_JIT']
            print(f'the same sim interpreted: {res[0]:.1f} s to JSON, {res[2]:.1f} CPU s, load '
                  f'{res[4]}')
        return 0
    print(f'| {"run":34s} | {"to JSON":9s} | {"exit":9s} | {"CPU":9s} | {"first odom":10s} | '
          f'{"load 1/5/15 min":16s} |')
    print('|' + '-' * 36 + '|' + '-' * 11 + '|' + '-' * 11 + '|' + '-' * 11 + '|' + '-' * 12 +
          '|' + '-' * 18 + '|')
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix='bench_startup_') as cache:
            _row('sim, empty cache', _run(root, cache, sim, 'sim cold'))
            _row('sim, warm cache', _run(root, cache, sim, 'sim warm'))
            if args.warm_repeat > 0:
                runs = [_run(root, cache, sim, 'sim warm') for _ in range(args.warm_repeat)]
                for i, what in ((0, 'to JSON'), (2, 'CPU')):
                    v = sorted(r[i] for r in runs)
                    print(f'  warm sim x{len(v)}, {what}: median {v[len(v) // 2]:.2f} s, '
                          f'{v[0]:.2f}-{v[-1]:.2f} s')
                for _ in range(3):
                    print(f'  {_split(root, cache)}  (load {_load()})', flush=True)
        if args.skip_launch:
            continue
        with tempfile.TemporaryDirectory(prefix='bench_startup_') as cache:
            res = _run(root, cache, launch, 'launch cold')
            _row('launch, empty cache', res, _first_plant(res[3]))
            res = _run(root, cache, launch, 'launch warm')
            _row('launch, warm cache', res, _first_plant(res[3]))
        with tempfile.TemporaryDirectory(prefix='bench_startup_') as cache:
            warm = ['-m', 'quad_fntsmc.cli', 'warm'] if _has_warm(root, cache) else \
                ['-c', OLD_WARM]
            res = _run(root, cache, warm, 'warm step')
            _row('setup.sh warm step, empty cache', (res[1], *res[1:]))
            res = _run(root, cache, launch, 'launch after warm')
            _row('launch after the warm step', res, _first_plant(res[3]))
            _row('sim after the warm step', _run(root, cache, sim, 'sim after warm'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
