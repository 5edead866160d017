"""Start and stop the node graph many times; count the clean shutdowns (issue 10). Not in CI.

    python benchmarks/stress_lifecycle.py [--runs 50] [--modes sigint,sigterm,peer,launcher]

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

Measured on the 2-core machine, ``--runs 20`` (4 min 44 s): 20 of 20 clean; slowest stop 1.14 s
(sigint), 1.08 s (sigterm), 0.85 s (peer), 0.06 s (launcher).
"""

import argparse
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quad_fntsmc import launcher  # noqa: E402

STOP_S = 2.0
"""Every node must be gone this long after the stop [s]."""
MODES = ('sigint', 'sigterm', 'peer', 'launcher')
PEER = 'attitude_controller'


def one_run(mode, domain, startup_s=90.0):
    """(clean, stop time [s], reason)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([sys.executable, '-m', 'quad_fntsmc.launcher', '--scenario', 'hover',
                             '--duration', '600', '--quiet'], env=env, cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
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
    while time.monotonic() - t0 < 30.0 and not all(
            map(launcher.process_gone, children.values())):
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
    return not reasons, stop_s, '; '.join(reasons)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--runs', type=int, default=50)
    p.add_argument('--modes', default=','.join(MODES))
    a = p.parse_args(argv)
    modes = a.modes.split(',')
    base = 100 + os.getpid() % 60
    stats = {m: [0, 0, 0.0] for m in modes}
    bad = []
    for i in range(a.runs):
        mode = modes[i % len(modes)]
        clean, stop_s, why = one_run(mode, base + i % 60)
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
