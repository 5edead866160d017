"""Start and stop the node graph many times; count the clean shutdowns (issue 10). Not in CI.

    python benchmarks/stress_lifecycle.py [--runs 50] [--modes sigint,sigterm,peer,launcher]
                                          [--load N] [--dump]

Each run starts ``python -m quad_fntsmc.launcher --scenario hover --duration 600`` (real time,
its own ``ROS_DOMAIN_ID``, discovery on localhost), waits for "graph running", and stops it one
way, the modes taking turns:

- ``sigint`` / ``sigterm``: the signal to the launcher. Clean: the launcher exits 130, no node
  "did not stop cleanly", and every node is gone within 2 s of the signal.
- ``peer``: SIGKILL to one node (the attitude controller). Clean: the launcher reports that node
  and exits 1, the *other* nodes stop cleanly, all within 2 s.
- ``launcher``: SIGKILL to the launcher. Clean: every node is gone within 2 s
  (PR_SET_PDEATHSIG).

Prints one line per run (an unclean one with the reason) and a row per mode (runs, clean,
slowest stop [s]); exits 1 if any run was unclean.

Measured on the 2-core machine: ``--modes sigint --runs 80 --dump`` 80 of 80 clean (slowest
stop 0.27 s, load 4-8); ``--modes sigterm,peer,launcher --runs 150 --dump``: peer and launcher
50 of 50 (0.24 s, 0.16 s), sigterm 49 of 50. The unclean one followed an edit of the core (a new
kernel cache): the plant was compiling its mixer at the SIGTERM, and its watchdog ended it (a node
compiling at a stop signal now exits 0 at about 1 s: ``nodes.common.COMPILE_STOP_S``). Then
``--modes sigterm --runs 50 --dump``, twice: 49 of 50 each, a node stuck in ``rcl_node_fini`` as
below (gdb: destroying its participant, Fast DDS ``set_listener`` waiting on a discovery listener
callback that is blocked on a mutex), and once more in the first 11 runs of a third (then
stopped); rclpy holds the GIL there, so the stop-signal thread could not run either. Since then a
node's teardown is bounded by a C timer (``nodes/exit_timer.py``, ``nodes.common.TEARDOWN_S``):
``--modes sigterm --runs 50 --dump`` 50 of 50 (slowest 0.16 s), ``--modes sigint,sigterm --runs 80
--dump`` 80 of 80 (0.16 s); the deadlock did not come up in those (the timer's path is tested in
``test/nodes/test_shutdown.py``). An
earlier ``--runs 200 --dump``, stopped after 152 runs: 38 of 38 for sigterm, peer and launcher,
sigint 37 of 38, the plant once stuck in ``rcl_node_fini`` (rclpy ``Node.destroy_node``), ended
by its shutdown watchdog at 3 s with exit 1. Before the fixes of ``nodes/common.run`` and the UDP profile
(``quad_fntsmc.domain.dds_env``), clean stops took 1.1-1.9 s and a killed peer up to 5 s.
"""

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quad_fntsmc import launcher  # noqa: E402
from quad_fntsmc.domain import lock_domain_id  # noqa: E402

STOP_S = 2.0
"""Every node must be gone this long after the stop [s]."""
MODES = ('sigint', 'sigterm', 'peer', 'launcher')
_LIVE = []
"""Launchers of the run in progress (killed, with their nodes, if this script is stopped)."""
PEER = 'attitude_controller'


def dump_stacks(children):
    """Print the stacks of every node in ``children`` ({name: pid}) that still runs: every
    thread's native backtrace from gdb (when installed; it resolves the C++ frames of rcl and
    Fast DDS that py-spy's unwinder may not), then py-spy's native and Python stacks (when
    installed). gdb goes first: while it is attached the node is stopped, its watchdog too."""
    spy = shutil.which('py-spy') or str(Path(sys.executable).with_name('py-spy'))
    gdb = shutil.which('gdb')
    for name, pid in children.items():
        if launcher.process_gone(pid):
            continue
        if gdb:
            out = subprocess.run([gdb, '-p', str(pid), '-batch', '-nx', '-ex',
                                  'thread apply all bt 30'], capture_output=True, text=True,
                                 timeout=120)
            print(f'--- {name} (pid {pid}): gdb, every thread ---\n{out.stdout}---', flush=True)
        if not Path(spy).exists():
            print(f'  {name} (pid {pid}) still runs; install py-spy for its stacks', flush=True)
            continue
        out = subprocess.run([spy, 'dump', '--native', '--pid', str(pid)], capture_output=True,
                             text=True, timeout=60)
        print(f'--- {name} (pid {pid}) still runs {STOP_S:g} s after the stop ---\n'
              f'{out.stdout}{out.stderr}---', flush=True)


def one_run(mode, domain, startup_s=90.0, dump=False):
    """(clean, stop time [s], reason)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    # the launcher's grace outlasts our STOP_S, so a node that hangs is still there to be dumped
    proc = subprocess.Popen([sys.executable, '-m', 'quad_fntsmc.launcher', '--scenario', 'hover',
                             '--duration', '600', '--quiet', '--grace', '20'], env=env, cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _LIVE[:] = [proc]
    lines = []
    reader = threading.Thread(target=lambda: [lines.append(x.rstrip()) for x in proc.stderr],
                              daemon=True)
    reader.start()
    deadline = time.monotonic() + startup_s
    while time.monotonic() < deadline and proc.poll() is None and \
            not any('graph running' in x for x in lines):
        time.sleep(0.05)
    children = launcher.node_processes(proc.pid)
    if not any('graph running' in x for x in lines) or len(children) != len(launcher.NODES):
        proc.kill()
        proc.wait()
        return False, float('nan'), 'did not start: ' + ' | '.join(lines[-3:])
    time.sleep(1.0)
    t0 = time.monotonic()
    if mode == 'sigint':
        proc.send_signal(signal.SIGINT)
    elif mode == 'sigterm':
        proc.send_signal(signal.SIGTERM)
    elif mode == 'peer':
        os.kill(children[PEER], signal.SIGKILL)
    else:
        proc.kill()
    dumped = not dump
    while time.monotonic() - t0 < 30.0 and not all(
            map(launcher.process_gone, children.values())):
        if not dumped and time.monotonic() - t0 > STOP_S:
            dump_stacks(children)
            dumped = True
        time.sleep(0.01)
    stop_s = time.monotonic() - t0
    try:
        code = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    reader.join(5)
    for pid in children.values():
        if not launcher.process_gone(pid):
            os.kill(pid, signal.SIGKILL)
    text = '\n'.join(lines)
    reasons = []
    if stop_s > STOP_S:
        reasons.append(f'nodes gone after {stop_s:.2f} s')
    if mode in ('sigint', 'sigterm') and code != launcher.EXIT_INTERRUPTED:
        reasons.append(f'launcher exit {code}')
    if mode == 'peer' and (code != launcher.EXIT_FAILED or PEER not in text):
        reasons.append(f'launcher exit {code} without naming {PEER}')
    unclean = re.findall(r"node '(\w+)' did not stop cleanly", text)
    if mode != 'launcher' and unclean:
        reasons.append(f'did not stop cleanly: {unclean}')
    if reasons and dump:
        print('--- the launcher\'s last output ---\n' + '\n'.join(lines[-40:]) + '\n---',
              flush=True)
    return not reasons, stop_s, '; '.join(reasons)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--runs', type=int, default=50)
    p.add_argument('--modes', default=','.join(MODES))
    p.add_argument('--load', type=int, default=0, metavar='N',
                   help='N busy-loop processes beside the graph (CI-like CPU load)')
    p.add_argument('--dump', action='store_true',
                   help='print the stacks (py-spy) of a node still running 2 s after the stop, '
                   'and the launcher\'s last output after an unclean run')
    a = p.parse_args(argv)
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(a.load)]
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        return _runs(a)
    finally:
        for proc in _LIVE:
            if proc.poll() is None:
                proc.kill()     # its nodes follow (PR_SET_PDEATHSIG)
                proc.wait()
        for hog in hogs:
            hog.kill()
            hog.wait()


def _runs(a):
    modes = a.modes.split(',')
    stats = {m: [0, 0, 0.0] for m in modes}
    bad = []
    for i in range(a.runs):
        mode = modes[i % len(modes)]
        # a domain id of its own, locked as the tests lock theirs (quad_fntsmc.domain), and
        # another each run, so a run never meets the last one's late traffic
        domain, lock = lock_domain_id(start=os.getpid() + i)
        try:
            clean, stop_s, why = one_run(mode, domain, dump=a.dump)
        finally:
            lock.close()
        s = stats[mode]
        s[0] += 1
        s[1] += int(clean)
        s[2] = max(s[2], stop_s if stop_s == stop_s else 0.0)
        print(f'run {i + 1}/{a.runs} {mode}: {"clean" if clean else "UNCLEAN: " + why} '
              f'(stopped in {stop_s:.2f} s)', flush=True)
        if not clean:
            bad.append((i + 1, mode, why))
    print('\n| mode | runs | clean | slowest stop [s] |\n|---|---:|---:|---:|')
    for m, (n, ok, worst) in stats.items():
        print(f'| {m} | {n} | {ok} | {worst:.2f} |')
    total = sum(s[1] for s in stats.values())
    print(f'\n{total} of {a.runs} shutdowns clean')
    return 0 if total == a.runs else 1


if __name__ == '__main__':
    sys.exit(main())
