"""A lean single-threaded executor for the node graph (the default; see ``common.make_executor``).

Why: rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python on every ``spin_once``
(entering every handle's context, every QoS-event waitable) and wraps every callback in a
``Task``. This executor keeps the entity list and the handles' in-use guards between iterations
and rebuilds them only when an entity is added or removed; each iteration re-adds the handles to
one ``WaitSet`` (rcl clears non-ready entries on every wait), waits, and calls every ready callback
directly. Coroutine callbacks still run, as rclpy ``Task`` objects. Measured on the 2-core
reference machine: lockstep graph 0.48x -> 0.68x real time with nothing else changed
(``benchmarks/bench_graph.py``); an Odometry echo node 287 -> 220 us of CPU per message
(``benchmarks/bench_executor.py``).

Semantics kept from rclpy: timers (any clock, including sim time), subscriptions (``raw`` too),
services, clients, guard conditions, waitables (QoS event handlers), ``create_task``, ``wake``,
Ctrl-C (the SIGINT guard condition) and context shutdown. Not kept: callback groups (single thread;
every callback runs to completion in turn) and rclpy's one-callback-per-``spin_once`` granularity
(here ``spin_once`` runs every callback that is ready).

It uses rclpy's own wait-set binding (``rclpy.impl.implementation_singleton``), the same one
rclpy's executors use, and private members of rclpy's ``Executor`` (``_guard``, ``_sigint_gc``).
So it is used only on the rclpy it was written and tested for (:data:`WRITTEN_FOR`, Jazzy):
:func:`supported` checks the installed version and the wait-set binding,
``common.make_executor`` those members, and it falls back to rclpy's SingleThreadedExecutor,
with a warning, on any other rclpy. ``QUAD_FNTSMC_EXECUTOR=single`` selects rclpy's executor outright.
"""

import contextlib
import importlib.metadata
import inspect
import time

from rclpy.executors import Executor, ShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.task import Task
from rclpy.waitable import NumberOfEntities


EVENTS_PERIOD_S = 0.05
"""The QoS event handlers (rclpy's waitables: matched, incompatible QoS or type, ...) are in
the wait set at most once per this wall time, not on every pass: they are a Python call each,
two or three per publisher and subscription (over 8 % of a composed graph's CPU when polled on
every pass), and none of them is urgent (a matched count 50 ms late starts a side stream 50 ms
late)."""

WRITTEN_FOR = ('7.1',)
"""rclpy versions (major.minor, ROS 2 Jazzy) whose private executor API this module uses."""


def rclpy_version():
    """The installed rclpy's version string, or None when it has no package metadata."""
    for dist in ('rclpy', 'ros-jazzy-rclpy'):
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None


def supported(version=None):
    """``(True, '')`` when the LeanExecutor can run on this rclpy (``version``: the installed
    one by default), else ``(False, reason)``."""
    version = rclpy_version() if version is None else version
    if version is None or '.'.join(version.split('.')[:2]) not in WRITTEN_FOR:
        return False, (f'rclpy {version or "(version unknown)"} is not the '
                       f'{"/".join(WRITTEN_FOR)} the lean executor was written for')
    if not hasattr(_rclpy, 'WaitSet'):
        return False, f'rclpy {version} has no WaitSet binding'
    return True, ''


class _Entities:
    """The nodes' entities of one wait-set layout, their handles held in use (not destroyed)."""

    def __init__(self, executor, nodes):
        self.stack = contextlib.ExitStack()
        self.subs, self.timers, self.services, self.clients, self.guards, self.waitables = \
            [], [], [], [], [], []
        counts = NumberOfEntities()
        for node in nodes:
            for dest, items in ((self.subs, node.subscriptions), (self.timers, node.timers),
                                (self.services, node.services), (self.clients, node.clients),
                                (self.guards, node.guards)):
                for entity in items:
                    self.stack.enter_context(entity.handle)
                    dest.append(entity)
            for waitable in node.waitables:
                self.stack.enter_context(waitable)
                self.waitables.append(waitable)
                counts += waitable.get_num_entities()
        self.own_guards = [gc for gc in (executor._guard, executor._sigint_gc) if gc is not None]
        for gc in self.own_guards:
            self.stack.enter_context(gc.handle)
        self.stack.enter_context(executor.context.handle)
        self.wake_guard = executor._guard
        self.wait_set = _rclpy.WaitSet(
            len(self.subs) + counts.num_subscriptions,
            len(self.guards) + len(self.own_guards) + counts.num_guard_conditions,
            len(self.timers) + counts.num_timers, len(self.clients) + counts.num_clients,
            len(self.services) + counts.num_services, counts.num_events,
            executor.context.handle)
        self.sub_handles = [(s.handle, s) for s in self.subs]
        self.timer_handles = [(t.handle, t) for t in self.timers]

    def close(self):
        # the wait set goes first and explicitly (not at garbage collection, which may come after
        # its context is gone), then the handles it pointed to are released
        self.wait_set.destroy_when_not_in_use()
        self.stack.close()


class LeanExecutor(Executor):
    """Single-threaded executor with a persistent entity list and direct callback calls."""

    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._entities = None
        self._pending = []      # coroutine Tasks not yet done
        self._events_due = 0.0  # time.monotonic() from which the event handlers are waited on
        self._changed = 0       # wake() calls: an entity was created or destroyed (and others)
        self._listed_at = 0     # _changed when the entity list was built
        self._alive_at = -1     # _changed when _alive_ids was taken
        self._alive_ids = set()

    # ----- entity bookkeeping ---------------------------------------------------------------
    def _current(self):
        # rebuilt after the executor's guard fired: rclpy triggers it on add_node / remove_node
        # and whenever a node creates or destroys an entity (Node._wake_executor)
        if self._entities is None:
            self._listed_at = self._changed
            self._entities = _Entities(self, self.get_nodes())
        return self._entities

    def wake(self):
        """rclpy's wake-up (a node calls it when it creates or destroys an entity), counted."""
        self._changed += 1
        super().wake()

    def _alive(self, entity):
        """False for a timer or subscription destroyed after this pass's entity list was built:
        the list holds its handle (in use, so not yet freed) until it is rebuilt after the next
        pass, and a timer due again meanwhile fired once more (so could a one-shot timer like
        the plant's configure timer, which would start a second control timer: sim time at
        twice the wall clock; a composed real-time run once stalled at half its duration)."""
        if self._changed == self._listed_at:
            return True
        if self._alive_at != self._changed:
            self._alive_at = self._changed
            self._alive_ids = {id(e) for node in self.get_nodes()
                               for e in (*node.timers, *node.subscriptions)}
        return id(entity) in self._alive_ids

    def _invalidate(self):
        if self._entities is not None:
            self._entities.close()
            self._entities = None

    def shutdown(self, timeout_sec=None):
        self._invalidate()
        return super().shutdown(timeout_sec)

    def remove_node(self, node):
        self._invalidate()
        super().remove_node(node)

    # ----- running callbacks ----------------------------------------------------------------
    def _call(self, callback, *args):
        result = callback(*args)
        if result is not None and inspect.isawaitable(result):
            self._run_task(Task(_await, (result,), {}, executor=self))

    def _run_task(self, task):
        task()
        if not task.done():
            self._pending.append(task)
        elif task.exception() is not None:
            raise task.exception()

    def _run_pending(self):
        with self._tasks_lock:
            created, self._tasks = self._tasks, []
        for task, _entity, _node in created:
            self._run_task(task)
        if self._pending:
            pending, self._pending = self._pending, []
            for task in pending:
                self._run_task(task)

    # ----- the loop ---------------------------------------------------------------------------
    def spin_once(self, timeout_sec=None):
        """Wait up to ``timeout_sec`` (None = forever) and run every callback that is ready."""
        if self._is_shutdown:
            raise ShutdownException()
        self._run_pending()
        if self._tasks:
            timeout_sec = 0.0       # tasks were created meanwhile: poll, do not block
        ents = self._current()
        ws = ents.wait_set
        ws.clear_entities()
        for handle, _s in ents.sub_handles:
            ws.add_subscription(handle)
        for handle, _t in ents.timer_handles:
            ws.add_timer(handle)
        for srv in ents.services:
            ws.add_service(srv.handle)
        for cli in ents.clients:
            ws.add_client(cli.handle)
        for gc in ents.guards:
            ws.add_guard_condition(gc.handle)
        for gc in ents.own_guards:
            ws.add_guard_condition(gc.handle)
        now = time.monotonic()
        events = bool(ents.waitables) and now >= self._events_due
        if events:
            self._events_due = now + EVENTS_PERIOD_S
            for waitable in ents.waitables:
                waitable.add_to_wait_set(ws)
        elif ents.waitables:    # back for them within EVENTS_PERIOD_S
            left = self._events_due - now
            timeout_sec = left if timeout_sec is None or timeout_sec < 0 else \
                min(timeout_sec, left)
        ws.wait(-1 if timeout_sec is None or timeout_sec < 0 else int(timeout_sec * 1e9))
        if self._is_shutdown:
            raise ShutdownException()
        if not self._context.ok():
            return
        rebuild = ents.wake_guard is not None and \
            ents.wake_guard.handle.pointer in ws.get_ready_entities('guard_condition')
        try:
            self._dispatch(ents, ws, events)
        finally:
            if rebuild:
                self._invalidate()  # an entity was added or removed: new layout next time

    def _dispatch(self, ents, ws, events=True):
        guards_ready = ws.get_ready_entities('guard_condition')
        for gc in ents.guards:
            if gc.handle.pointer in guards_ready and gc.callback is not None:
                self._call(gc.callback)
        timers_ready = ws.get_ready_entities('timer')
        if timers_ready:
            for handle, tmr in ents.timer_handles:
                if handle.pointer in timers_ready and self._alive(tmr) and \
                        handle.is_timer_ready():
                    handle.call_timer()
                    self._call(tmr.callback)
        subs_ready = ws.get_ready_entities('subscription')
        if subs_ready:
            for handle, sub in ents.sub_handles:
                if handle.pointer in subs_ready and self._alive(sub):
                    info = handle.take_message(sub.msg_type, sub.raw)
                    if info is not None:
                        if sub._callback_type is sub.CallbackType.MessageOnly:
                            self._call(sub.callback, info[0])
                        else:
                            self._call(sub.callback, *info)
        services_ready = ws.get_ready_entities('service')
        if services_ready:
            for srv in ents.services:
                if srv.handle.pointer in services_ready:
                    request, header = srv.handle.service_take_request(srv.srv_type.Request)
                    if header is not None:
                        self._serve(srv, request, header)
        clients_ready = ws.get_ready_entities('client')
        if clients_ready:
            for cli in ents.clients:
                if cli.handle.pointer in clients_ready:
                    execute = self._take_client(cli)
                    if execute is not None:
                        self._run_task(Task(execute, (), {}, executor=self))
        for waitable in ents.waitables if events else ():
            if waitable.is_ready(ws):
                data = waitable.take_data()
                self._run_task(Task(waitable.execute, (data,), {}, executor=self))

    def _serve(self, srv, request, header):
        response = srv.callback(request, srv.srv_type.Response())
        if inspect.isawaitable(response):
            async def reply(pending=response):
                srv.send_response(await pending, header)
            self._run_task(Task(reply, (), {}, executor=self))
        else:
            srv.send_response(response, header)


async def _await(awaitable):
    return await awaitable
