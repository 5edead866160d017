"""Where the batched simulator's chunks are flown: in this process, or on a Dask cluster.

:func:`..montecarlo.fly_batch` turns one set of runs into a :class:`Batch` (one row per run:
initial state, true vehicle, disturbance, noise levels and seed, controller parameters; shared:
controller kind, reference table, rates, metric start) and hands a list of them to an executor,
which returns one online-figure array per batch (``(runs, sim.ACC_SIZE)``, rows in run order).
Every path through ``montecarlo``, ``tune`` and ``report`` goes through :meth:`run`:

- :class:`InProcess` (the default): ``sim.simulate_batch`` chunk by chunk, numba's parallel
  threads inside each chunk;
- :class:`DaskExecutor` (``--cluster tcp://HOST:8786`` for a running scheduler, ``local:N`` for a
  ``LocalCluster`` of N one-thread worker processes): each chunk is one Dask task; a worker flies
  its rows one after the other with ``sim.simulate_one`` (the kernel ``simulate_batch`` runs per
  row, compiled once per worker process and kept; loaded from numba's on-disk cache when the core
  sources are unchanged), several chunks at once when the worker has several threads
  (``simulate_one`` releases the GIL).

A run's figures depend only on its row (its counter-based noise and gust seeds), never on the
chunk it is flown in or on the worker, so every chunking and every executor gives the same rows,
bit for bit (test_cluster checks ``local:2`` against in-process, ``==``).

Failure and interruption on a cluster: the scheduler keeps each chunk's task (its input rows
included) until its result is back, so a chunk whose worker dies is run again elsewhere (at most
``distributed.scheduler.allowed-failures`` times, then :class:`~quad_fntsmc.errors.LinkError`);
each result fills its own rows once. Any exception in the client (Ctrl-C included) cancels every
future of the call before it propagates; queued chunks never start, and a running one stops
before its next row (the worker checks its own task state between rows: one flight, tens of ms).

Version check: at connect time every worker's ``quad_fntsmc.__version__``, digest of the core
sources (the key of numba's cache folder, ``core.jitcache``) and numba and numpy versions must
equal the client's (:func:`identity`), or the connection is refused
(:class:`~quad_fntsmc.errors.ConfigError` naming the workers and both values); every chunk
checks it again on its worker, so a worker that joins later with other code fails the run
instead of mixing results.
"""

import logging
import math
import os
import time
import uuid
from dataclasses import dataclass

import numpy as np

from quad_fntsmc.core import jitcache, sim
from quad_fntsmc.errors import ConfigError, LinkError

INSTALL_HINT = "pip install 'quad_fntsmc[cluster]' (or: pip install 'dask[distributed]')"
CONNECT_TIMEOUT_S = 10.0
"""Default time [s] to reach a scheduler and see its first worker."""
INPROCESS_CHUNK = 100
"""Runs per ``simulate_batch`` call in-process (its parallel threads split each chunk)."""
CHUNKS_PER_THREAD = 4
"""A cluster's default chunk: the runs of a call / (this x the workers' threads), so that a slow
or lost chunk delays the end little and the progress bar moves."""
MIN_CHUNK = 8
"""Smallest default chunk on a cluster [runs] (shipping a chunk costs a few ms; see
docs/cluster.md and benchmarks/bench_cluster.py)."""
LOCAL_WORKER_CONFIG = {'distributed.worker.profile.enabled': False}
"""Dask settings of a ``local:N`` cluster's workers (docs/cluster.md gives them for
``dask worker``)."""
IN_FLIGHT_PER_THREAD = 2 * CHUNKS_PER_THREAD
"""Chunks submitted and not yet back, per worker thread, at most (bounds the data the scheduler
holds when a call has many batches, e.g. the vehicle range: one batch per vehicle)."""
MAX_CHUNK = 500
"""Largest default chunk on a cluster [runs] (a lost chunk costs at most this many re-runs)."""


# ---------------------------------------------------------------------------------------------
@dataclass
class Batch:
    """The arrays of one set of runs of one scenario and controller (one row per run).

    Attributes:
        kind: the controller's kernel code (``controllers.KIND``); ref_table: (n_ctrl, ·) the
        reference per control step; dt_phys [s]; ctrl_every, pos_every: decimations [-];
        metric_start [s]; pos_mem, att_mem: sizes of the controllers' memories (start at zero).
        x (n, ·) initial states; veh (n, ·) true vehicles; dist (n, ·) disturbances; noise (n, 4)
        noise levels; seeds (n,) noise seeds; pos_params, att_params (n, ·) controller params.
    """

    kind: int
    ref_table: np.ndarray
    dt_phys: float
    ctrl_every: int
    pos_every: int
    metric_start: float
    pos_mem: int
    att_mem: int
    x: np.ndarray
    veh: np.ndarray
    dist: np.ndarray
    noise: np.ndarray
    seeds: np.ndarray
    pos_params: np.ndarray
    att_params: np.ndarray

    @property
    def runs(self):
        """Number of rows (runs)."""
        return int(self.x.shape[0])

    def shared(self):
        """What every chunk of this batch shares (a tuple, shipped once per batch)."""
        return (int(self.kind), np.ascontiguousarray(self.ref_table), float(self.dt_phys),
                int(self.ctrl_every), int(self.pos_every), float(self.metric_start),
                int(self.pos_mem), int(self.att_mem))

    def rows(self, a, b):
        """The per-run arrays of rows ``a:b`` (contiguous copies)."""
        return tuple(np.ascontiguousarray(v[a:b]) for v in
                     (self.x, self.veh, self.dist, self.noise, self.seeds, self.pos_params,
                      self.att_params))


def fly_rows_batch(shared, rows):
    """Fly ``rows`` with ``sim.simulate_batch`` (numba's parallel threads); returns acc."""
    kind, ref, dt_phys, ctrl_every, pos_every, metric_start, pmem, amem = shared
    x, veh, dist, noise, seeds, pp, ap = rows
    n = x.shape[0]
    acc = np.zeros((n, sim.ACC_SIZE))
    sim.simulate_batch(kind, x, veh, dist, noise, seeds, pp, np.zeros((n, pmem)), ap,
                       np.zeros((n, amem)), ref, dt_phys, ctrl_every, pos_every, metric_start,
                       acc)
    return acc


def fly_rows_serial(shared, rows, stop=None):
    """Fly ``rows`` one after the other with ``sim.simulate_one`` in this thread (what
    ``simulate_batch`` runs per row); returns acc, or None if ``stop()`` (checked before each
    row) turned true."""
    kind, ref, dt_phys, ctrl_every, pos_every, metric_start, pmem, amem = shared
    x, veh, dist, noise, seeds, pp, ap = rows
    n = x.shape[0]
    acc = np.zeros((n, sim.ACC_SIZE))
    empty = np.zeros((0, sim.LOG_SIZE))
    for b in range(n):
        if stop is not None and stop():
            return None
        sim.simulate_one(kind, x[b], veh[b], dist[b], noise[b], seeds[b], pp[b], np.zeros(pmem),
                         ap[b], np.zeros(amem), ref, dt_phys, ctrl_every, pos_every,
                         metric_start, acc[b], empty)
    return acc


def _check_chunk(chunk):
    if chunk is None:
        return None
    chunk = int(chunk)
    if chunk < 1:
        msg = f'chunk: {chunk} must be >= 1 runs'
        raise ConfigError(msg)
    return chunk


def _spans(n, chunk):
    return [(a, min(a + chunk, n)) for a in range(0, n, chunk)]


# ---------------------------------------------------------------------------------------------
class InProcess:
    """Today's path: every chunk in this process, ``sim.simulate_batch`` (numba threads)."""

    description = 'in-process'

    def default_chunk(self, runs):
        """Runs per chunk when the caller names none."""
        return INPROCESS_CHUNK

    def run(self, batches, chunk=None, progress=None):
        """Fly every :class:`Batch`; returns ``(accs, wall_s)``: one ``(runs, ACC_SIZE)`` array
        per batch and the integration wall time [s]. ``progress.update(k)`` after each chunk."""
        chunk = _check_chunk(chunk)
        out, wall = [], 0.0
        for batch in batches:
            shared = batch.shared()
            acc = np.zeros((batch.runs, sim.ACC_SIZE))
            for a, b in _spans(batch.runs, chunk or self.default_chunk(batch.runs)):
                t0 = time.perf_counter()
                acc[a:b] = fly_rows_batch(shared, batch.rows(a, b))
                wall += time.perf_counter() - t0
                if progress is not None:
                    progress.update(b - a)
            out.append(acc)
        return out, wall

    def close(self):
        """Nothing to release."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------------------------------------
_CORE_DIGEST = None
_STOPPED = 0


def identity():
    """What must match between the client and every worker: ``{'quad_fntsmc': version,
    'core_sources': digest, 'numba': version, 'numpy': version}`` (the digest of the core
    sources keys numba's cache folder, ``core.jitcache``; numba and numpy because the same rows
    need the same compiler and math)."""
    global _CORE_DIGEST
    import numba

    import quad_fntsmc
    if _CORE_DIGEST is None:
        _CORE_DIGEST = os.path.basename(jitcache.cache_dir()).split('-', 1)[1]
    return {'quad_fntsmc': quad_fntsmc.__version__, 'core_sources': _CORE_DIGEST,
            'numba': numba.__version__, 'numpy': np.__version__}


def _mismatch(mine, theirs):
    return ', '.join(f'{k} {theirs.get(k)!r} (client: {mine[k]!r})' for k in mine
                     if theirs.get(k) != mine[k])


def warm_up():
    """Load (or compile) the kernel a worker flies with, once per process (a 10 ms flight)."""
    from quad_fntsmc.core.scenarios import get_scenario
    sim.run(get_scenario('hover').with_(duration=0.01, metric_start=0.0), 'pid', log=False)
    return os.getpid()


def _task_cancelled():
    """True when the chunk this worker thread runs is no longer wanted (the client cancelled
    it): read from the worker's own task state, no message."""
    from distributed import get_worker
    from distributed.worker import thread_state
    try:
        ts = get_worker().state.tasks.get(thread_state.key)
    except (ValueError, AttributeError):          # not inside a task of a worker
        return False
    return ts is None or ts.state in ('cancelled', 'released', 'forgotten')


def fly_chunk_remote(shared, rows, expected):
    """A chunk's task on a worker: refuse other code (``expected`` = the client's
    :func:`identity`), then fly the rows, stopping between two rows once the chunk is
    cancelled; returns ``(acc, kernel_s)`` (``acc`` None when stopped)."""
    mine = identity()
    if mine != expected:
        import socket
        msg = (f'worker on {socket.gethostname()} (pid {os.getpid()}) runs other code: '
               f'{_mismatch(expected, mine)}; install the same quad_fntsmc on every worker')
        raise ConfigError(msg)
    global _STOPPED
    t0 = time.perf_counter()
    acc = fly_rows_serial(shared, rows, _task_cancelled)
    if acc is None:
        _STOPPED += 1
    return acc, time.perf_counter() - t0


def stopped_chunks():
    """Chunks this worker process stopped before their end because they were cancelled."""
    return _STOPPED


def _keep(value):
    return value


def parse_cluster(spec):
    """``'local:N'`` -> ``('local', N)``, ``'tcp://HOST:PORT'`` -> ``('tcp', spec)``; else
    ConfigError."""
    text = str(spec).strip()
    if text.startswith('local:'):
        try:
            n = int(text[len('local:'):])
        except ValueError:
            n = 0
        if n < 1:
            msg = f'--cluster {spec!r}: local:N needs a whole number of workers N >= 1'
            raise ConfigError(msg)
        return 'local', n
    if text.startswith(('tcp://', 'tls://')) and len(text) > len('tcp://'):
        return 'tcp', text
    msg = (f'--cluster {spec!r}: expected tcp://HOST:PORT (a running dask scheduler, e.g. '
           f'tcp://10.0.0.5:8786) or local:N (N local worker processes)')
    raise ConfigError(msg)


class DaskExecutor:
    """Chunks as Dask futures on a cluster (see module doc).

    ``spec``: ``tcp://HOST:PORT`` or ``local:N``; ``timeout_s``: time to reach the scheduler and
    see a worker [s]. Raises ConfigError (install hint) without dask, ConfigError when the
    scheduler is unreachable, has no worker, or a worker runs other code.
    """

    def __init__(self, spec, timeout_s=CONNECT_TIMEOUT_S):
        mode, target = parse_cluster(spec)
        try:
            import distributed
        except ImportError as exc:
            msg = f'--cluster needs Dask ({exc}); {INSTALL_HINT}'
            raise ConfigError(msg) from None
        self.spec = str(spec)
        self.description = f'dask {self.spec}'
        self.timeout_s = float(timeout_s)
        self.cluster = None
        self.client = None
        self.last_run = None
        """Figures of the last :meth:`run`: chunks, wall_s, kernel_s (summed over the workers'
        chunks: the flying itself), threads."""
        self._as_completed = distributed.as_completed
        self._killed = distributed.KilledWorker
        try:
            if mode == 'local':
                import dask
                # the workers' statistical profiler samples every thread each 10 ms: CPU taken
                # from the flying, for a dashboard no one opens here
                with dask.config.set(LOCAL_WORKER_CONFIG):
                    self.cluster = distributed.LocalCluster(
                        n_workers=target, threads_per_worker=1, processes=True,
                        host='127.0.0.1', dashboard_address=':0',
                        silence_logs=logging.CRITICAL)
                address = self.cluster
            else:
                address = target
            try:
                self.client = distributed.Client(address, timeout=self.timeout_s)
            except (OSError, TimeoutError) as exc:
                msg = (f'--cluster {self.spec}: no Dask scheduler answered within '
                       f'{self.timeout_s:g} s ({exc}); start one with `dask scheduler` '
                       f'(docs/cluster.md)')
                raise ConfigError(msg) from None
            try:
                self.client.wait_for_workers(1, timeout=self.timeout_s)
            except TimeoutError:
                msg = (f'--cluster {self.spec}: the scheduler has no worker after '
                       f'{self.timeout_s:g} s; start some with `dask worker {self.spec}`')
                raise ConfigError(msg) from None
            self.check_workers()
            self.client.run(warm_up)
        except BaseException:
            self.close()
            raise

    def check_workers(self):
        """Refuse (ConfigError) if any worker's :func:`identity` differs from the client's."""
        mine = identity()
        theirs = self.client.run(identity)
        bad = {w: i for w, i in theirs.items() if i != mine}
        if bad:
            lines = '; '.join(f'{w}: {_mismatch(mine, i)}' for w, i in sorted(bad.items()))
            msg = (f'--cluster {self.spec}: {len(bad)} of {len(theirs)} workers run other code '
                   f'than this client ({lines}); install the same quad_fntsmc everywhere')
            raise ConfigError(msg)
        return theirs

    @property
    def threads(self):
        """Worker threads of the cluster now."""
        return max(sum(self.client.nthreads().values()), 1)

    def default_chunk(self, runs, threads=None):
        """Runs per chunk when the caller names none: sized to the workers' ``threads`` (None:
        ask the scheduler; module constants)."""
        per = math.ceil(runs / (CHUNKS_PER_THREAD * (threads or self.threads)))
        return int(min(max(per, MIN_CHUNK), MAX_CHUNK))

    def run(self, batches, chunk=None, progress=None):
        """As :meth:`InProcess.run`; ``wall_s`` is the wall time from the first submit to the
        last result. Chunks of every batch are in flight together, at most
        :data:`IN_FLIGHT_PER_THREAD` x the workers' threads at a time (a batch's shared part is
        sent with its first chunk and released after its last)."""
        chunk = _check_chunk(chunk)
        client = self.client
        expected = identity()
        tag = uuid.uuid4().hex[:8]
        accs = [np.zeros((b.runs, sim.ACC_SIZE)) for b in batches]
        filled = [np.zeros(b.runs, dtype=bool) for b in batches]
        threads = self.threads
        spans = [_spans(b.runs, chunk or self.default_chunk(b.runs, threads)) for b in batches]
        todo = iter([(j, a, b) for j, sp in enumerate(spans) for a, b in sp])
        left = [len(sp) for sp in spans]
        shared, live, where = {}, {}, {}
        ac = self._as_completed()
        kernel_s = 0.0

        def submit_next():
            item = next(todo, None)
            if item is None:
                return
            j, a, b = item
            if j not in shared:
                shared[j] = client.submit(_keep, batches[j].shared(), key=f'batch-{tag}-{j}')
            f = client.submit(fly_chunk_remote, shared[j], batches[j].rows(a, b), expected,
                              key=f'fly_chunk-{tag}-{j}-{a}')
            live[f.key] = f
            where[f.key] = item
            ac.add(f)

        t0 = time.perf_counter()
        try:
            for _ in range(IN_FLIGHT_PER_THREAD * threads):
                submit_next()
            for f in ac:
                j, a, b = where[f.key]
                try:
                    acc, k_s = f.result()
                except self._killed as exc:
                    msg = (f'--cluster {self.spec}: chunk of runs {a}-{b - 1} killed its '
                           f'workers too often ({exc}); see the workers\' logs')
                    raise LinkError(msg) from None
                if (acc is None or acc.shape != (b - a, sim.ACC_SIZE)
                        or filled[j][a:b].any()):
                    msg = f'chunk {a}-{b - 1} of batch {j}: a second or malformed result'
                    raise LinkError(msg)
                accs[j][a:b] = acc
                filled[j][a:b] = True
                kernel_s += k_s
                del live[f.key]
                left[j] -= 1
                if left[j] == 0:
                    del shared[j]                 # released: no chunk needs it any more
                if progress is not None:
                    progress.update(b - a)
                submit_next()
        except BaseException:
            client.cancel(list(live.values()) + list(shared.values()), force=True)
            raise
        wall = time.perf_counter() - t0
        if not all(f.all() for f in filled):
            msg = f'--cluster {self.spec}: results missing for some runs'
            raise LinkError(msg)
        self.last_run = {'chunks': len(where), 'wall_s': wall, 'kernel_s': kernel_s,
                         'threads': threads}
        return accs, wall

    def close(self):
        """Close the client (and the LocalCluster this executor started)."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def connect(spec=None, timeout_s=CONNECT_TIMEOUT_S):
    """The executor for ``--cluster spec``: InProcess for None or '', else a DaskExecutor."""
    if spec is None or not str(spec).strip():
        return InProcess()
    return DaskExecutor(spec, timeout_s)
