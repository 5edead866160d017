"""Monte Carlo and tuning on Dask (issue 13): ``local:2`` gives exactly the in-process rows and
the same tuned gains, a worker killed mid-run loses nothing, Ctrl-C leaves no task behind, and
bad input (no dask, an unreachable scheduler, workers with other code) is refused.

One LocalCluster of two one-thread worker processes is shared by the module (``cluster``).
"""

import json
import os
import signal
import socket
import sys
import threading
import time

import numpy as np
import pytest

from quad_fntsmc import cli
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.evaluation import executor as ex
from quad_fntsmc.evaluation import montecarlo as mc
from quad_fntsmc.evaluation import tune as tn
from quad_fntsmc.evaluation import vehicle_range as vr

SHORT = get_scenario('figure8_wind').with_(duration=3.0, metric_start=1.0)
LONG = get_scenario('figure8_wind').with_(duration=8.0, metric_start=2.0)
"""8k physics steps per run: a chunk of 8 runs takes ~0.1 s on a free core."""


def _dask():
    try:
        import distributed
    except ImportError as exc:
        if os.environ.get('CI'):
            pytest.fail(f'CI must install the cluster extra (scripts/setup.sh): {exc}')
        pytest.skip(f'dask.distributed not installed ({exc}); pip install .[cluster]')
    return distributed


@pytest.fixture(scope='module')
def cluster():
    """A DaskExecutor on ``local:2`` for the whole module."""
    _dask()
    import cloudpickle
    cloudpickle.register_pickle_by_value(sys.modules[__name__])    # helpers run on workers
    with ex.DaskExecutor('local:2', timeout_s=60.0) as e:
        yield e


def _set_attr(module, name, value):
    """On a worker: ``module.name = value``; returns the old value."""
    import importlib
    mod = importlib.import_module(module)
    old = getattr(mod, name)
    setattr(mod, name, value)
    return old


def _executing(dask_worker):
    return [str(ts.key) for ts in dask_worker.state.executing]


def _scheduler_keys(dask_scheduler):
    return [str(k) for k in dask_scheduler.tasks]


def _ours(keys):
    return [k for k in keys if k.startswith(('fly_chunk-', 'batch-'))]


def _wait_idle(client, timeout_s):
    """Seconds until the scheduler holds none of our tasks and no worker executes one."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        sched = _ours(client.run_on_scheduler(_scheduler_keys))
        running = [k for keys in client.run(_executing).values() for k in _ours(keys)]
        if not sched and not running:
            return time.monotonic() - t0
        time.sleep(0.1)
    msg = f'still busy after {timeout_s} s: scheduler {sched}, workers {running}'
    raise AssertionError(msg)


# ---------------------------------------------------------------------------------------------
def test_local2_montecarlo_equals_in_process_row_for_row(cluster):
    names = ['fntsmc_rbfnn', 'se3']
    local = mc.run_montecarlo(SHORT, names, 17, seed=5, chunk=100)
    for chunk in (None, 5):                     # 3 and 4 chunks
        dist = mc.run_montecarlo(SHORT, names, 17, seed=5, chunk=chunk, executor=cluster)
        for name in names:
            assert len(dist.metrics[name]) == 17
            assert dist.metrics[name] == local.metrics[name], (name, chunk)   # exact
            assert json.dumps(dist.summary[name]) == json.dumps(local.summary[name])
    assert cluster.default_chunk(17) == ex.MIN_CHUNK        # 17 runs, 2 threads: 3 chunks
    assert cluster.default_chunk(10_000) == 500 and cluster.default_chunk(2000) == 250


def test_cli_montecarlo_on_a_running_scheduler_prints_the_in_process_json(cluster, capsys):
    args = ['montecarlo', '--scenario', 'hover', '--controller', 'se3,pid', '--runs', '5',
            '--seed', '4', '--wind', '2', '--json', '--no-progress']
    assert cli.main(args) == 0
    local = json.loads(capsys.readouterr().out)
    address = cluster.client.scheduler.address
    assert address.startswith('tcp://')
    assert cli.main(args + ['--cluster', address]) == 0
    dist = json.loads(capsys.readouterr().out)
    assert dist['controllers'] == local['controllers']
    assert dist['sampling'] == local['sampling']


def _plain(gains):
    """Nested gain mappings with arrays -> nested dicts of lists (exact values)."""
    if isinstance(gains, dict):
        return {k: _plain(v) for k, v in gains.items()}
    return np.asarray(gains).tolist()


def test_seeded_tune_on_local2_finds_the_same_gains(cluster):
    def run(executor):
        problem = tn.make_problem('fntsmc_rbfnn', ['step', 'hover'], samples=2, seed=3,
                                  duration=5.0, executor=executor)
        return problem, tn.tune(problem, budget=16, seed=1)

    p_local, local = run(None)
    p_dist, dist = run(cluster)
    assert p_local.chunk == 400 and p_dist.chunk is None       # sized to the workers
    assert 8 < dist.evaluations == local.evaluations <= 16      # DE ran a generation
    assert dist.best_cost == local.best_cost
    assert _plain(dist.best_gains) == _plain(local.best_gains)
    assert [h[1] for h in dist.history] == [h[1] for h in local.history]


def test_vehicle_range_on_local2_equals_the_in_process_rows(cluster):
    """The report's vehicle-range sweep: one-run batches of their own vehicle, rate and
    reference, through the executor; rows equal ``sim.run`` in threads."""
    samples = vr.sample_range(3, seed=1)
    assert len({s.rate_hz for s in samples}) == 3         # 250, 500 and 1000 Hz
    local = vr.fly(samples)
    dist = vr.fly(samples, executor=cluster)
    assert len(dist) == 3 * len(vr.CONTROLLERS) == cluster.last_run['chunks']
    assert dist == local


def test_a_worker_killed_mid_run_gives_the_complete_result(cluster):
    """SIGKILL the worker process executing a chunk once the first chunk is back: its chunk is
    re-run (the nanny restarts the worker), every run is there once, equal to in-process."""
    client = cluster.client
    samples = mc.sample_runs(LONG, 48, seed=8)
    args = (LONG, 'fntsmc_rbfnn', samples.vehicles, samples.disturbances,
            list(samples.noise_seed))
    local, _ = mc.fly_batch(*args)
    pids = client.run(os.getpid)
    killed = []

    class KillOnce:
        done = 0

        def update(self, k):
            self.done += k
            if killed:
                return
            for worker, keys in client.run(_executing).items():
                if _ours(keys):
                    os.kill(pids[worker], signal.SIGKILL)
                    killed.append((worker, pids[worker], keys))
                    return

    bar = KillOnce()
    dist, _ = mc.fly_batch(*args, chunk=8, progress=bar, executor=cluster)
    assert killed, 'no chunk was running when a chunk came back: nothing was killed'
    worker, pid, keys = killed[0]
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)                        # that process is gone
    assert bar.done == 48                      # every chunk counted once
    assert len(dist) == 48
    assert dist == local
    client.wait_for_workers(2, timeout=60)     # the nanny's new worker, for the next tests
    assert pid not in client.run(os.getpid).values()


def test_ctrl_c_cancels_every_future_and_stops_the_running_chunks(cluster):
    """SIGINT while both workers fly a chunk of 320 runs (>= 2.5 s each on a free core): the
    client raises KeyboardInterrupt, the scheduler forgets every task, both running chunks stop
    before their end (at their next row) and the queued one never starts."""
    from distributed import get_task_stream
    client = cluster.client
    stopped = sum(client.run(ex.stopped_chunks).values())
    samples = mc.sample_runs(LONG, 960, seed=9)
    stop, sent = threading.Event(), []

    def interrupt():
        deadline = time.monotonic() + 60.0
        while not stop.is_set() and time.monotonic() < deadline:
            busy = [k for keys in client.run(_executing).values() for k in _ours(keys)]
            if len(busy) == 2:
                time.sleep(0.3)
                sent.append(time.monotonic())
                os.kill(os.getpid(), signal.SIGINT)      # Ctrl-C while the client waits
                return
            time.sleep(0.05)

    with get_task_stream(client) as stream:
        threading.Thread(target=interrupt, daemon=True).start()
        try:
            with pytest.raises(KeyboardInterrupt):
                mc.fly_batch(LONG, 'pid', samples.vehicles, samples.disturbances,
                             list(samples.noise_seed), chunk=320, executor=cluster)
        finally:
            stop.set()
        assert sent, 'the two chunks were never seen running together'
        _wait_idle(client, timeout_s=30.0)
        idle = time.monotonic() - sent[0]
    assert sum(client.run(ex.stopped_chunks).values()) - stopped == 2
    assert [t for t in stream.data if str(t['key']).startswith('fly_chunk-')] == []
    assert idle < 10.0, f'workers busy {idle:.1f} s after Ctrl-C'   # 2.5-15 s without the stop


# ---------------------------------------------------------------------------------------------
def test_workers_with_other_code_are_refused_at_connect_and_per_chunk(cluster):
    client = cluster.client
    address = client.scheduler.address
    worker = sorted(client.nthreads())[0]
    for module, name, value, field in (('quad_fntsmc', '__version__', '9.9.9', 'quad_fntsmc'),
                                       ('quad_fntsmc.evaluation.executor', '_CORE_DIGEST',
                                        'deadbeefdeadbeef', 'core_sources')):
        old = client.run(_set_attr, module, name, value, workers=[worker])[worker]
        try:
            with pytest.raises(ConfigError, match=f"1 of 2 workers.*{worker}: {field} "
                                                  f"'{value}' \\(client: "):
                ex.DaskExecutor(address, timeout_s=10.0)
            # a worker that changed after the connect check fails the run, never mixes
            with pytest.raises(ConfigError, match=f"runs other code: {field} '{value}'"):
                mc.fly_batch(SHORT, 'pid', [SHORT.vehicle] * 8, [SHORT.disturbance] * 8,
                             list(range(8)), chunk=1, executor=cluster)
        finally:
            client.run(_set_attr, module, name, old, workers=[worker])
        _wait_idle(client, timeout_s=10.0)
    cluster.check_workers()                    # restored


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_fails_within_its_timeout_writing_nothing(tmp_path, capsys):
    _dask()
    png, out = tmp_path / 'mc.png', tmp_path / 'gains.yaml'
    address = f'tcp://127.0.0.1:{_free_port()}'
    t0 = time.monotonic()
    rc = cli.main(['montecarlo', '--scenario', 'hover', '--runs', '2', '--json', '--plot',
                   str(png), '--cluster', address, '--cluster-timeout', '2'])
    elapsed = time.monotonic() - t0
    cap = capsys.readouterr()
    assert rc == 2 and cap.out == ''
    assert f'--cluster {address}: no Dask scheduler answered within 2 s' in cap.err
    assert elapsed < 8.0
    rc = cli.main(['tune', '--controller', 'pid', '--scenarios', 'hover', '--budget', '6',
                   '--samples', '1', '--duration', '2', '--out', str(out), '--no-progress',
                   '--cluster', address, '--cluster-timeout', '1'])
    assert rc == 2 and 'no Dask scheduler answered within 1 s' in capsys.readouterr().err
    rc = cli.main(['report', '--out', str(tmp_path / 'results'), '--readme',
                   str(tmp_path / 'README.md'), '--cluster', address, '--cluster-timeout', '1'])
    assert rc == 2 and 'no Dask scheduler answered within 1 s' in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_scheduler_without_workers_is_refused():
    distributed = _dask()
    with distributed.LocalCluster(n_workers=0, processes=False, protocol='tcp://',
                                  host='127.0.0.1', dashboard_address=':0') as lc:
        with pytest.raises(ConfigError, match='the scheduler has no worker after 1 s; start '
                                              'some with `dask worker tcp://'):
            ex.DaskExecutor(lc.scheduler_address, timeout_s=1.0)


def test_without_dask_cluster_is_refused_with_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, 'distributed', None)      # import distributed fails
    with pytest.raises(ConfigError, match=r"--cluster needs Dask .*pip install "
                                          r"'quad_fntsmc\[cluster\]'"):
        ex.connect('local:2')
    assert isinstance(ex.connect(None), ex.InProcess)


@pytest.mark.parametrize('spec', ['local:0', 'local:x', '10.0.0.5:8786', 'http://x:8786', 'tcp://'])
def test_bad_cluster_specs_are_refused(spec):
    with pytest.raises(ConfigError, match='--cluster'):
        ex.parse_cluster(spec)
    assert ex.parse_cluster('local:3') == ('local', 3)
    assert ex.parse_cluster('tcp://10.0.0.5:8786') == ('tcp', 'tcp://10.0.0.5:8786')
