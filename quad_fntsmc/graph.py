"""The node graph, described once: which nodes run and the parameters each is started with.

``quad-fntsmc launch`` (separate processes) and ``launch/sim.launch.py`` (``ros2 launch`` on a
full ROS 2 install) both build their node list from :class:`Graph`, so they cannot disagree.
Which nodes run depends on the command level the plant is flown with (docs/interfaces.md):

============  ===============================================================================
``wrench``    trajectory -> position_controller -> attitude_controller (``output: wrench``)
              -> plant
``attitude``  trajectory -> position_controller -> plant (the autopilot's or the sim's inner
              loop flies the attitude; no attitude node)
``rates``     trajectory -> position_controller -> attitude_controller (``output: rates``)
              -> plant
============  ===============================================================================

The parameters here are what a launch decides per run (lockstep, scenario, controller, level,
backend, durations); everything else comes from the params file (``config/quad_fntsmc.yaml``).
Over an autopilot (``backend: mavlink``) the graph runs at the autopilot's stream rate
(``stream_rate_hz``, 50 Hz): the loops run on each odometry sample (``trigger: odom``), and the
trajectory waits for ``~/start`` and is then flown from where the vehicle hovers
(``start_on_request``, ``anchor: odom``).
In lockstep no node needs rclpy's sim-time clock for its loop (the controllers take time from
their inputs' stamps, the trajectory from the ``/clock`` ticks it subscribes itself), so
``use_sim_time`` stays false unless asked for (log stamps in sim time).
"""

from dataclasses import dataclass, field
from typing import Mapping, NamedTuple, Optional

LEVELS = ('wrench', 'attitude', 'rates')


AUTOPILOT_POSITION_PARAMS = {'predict_lag_s': 0.02, 'schedule.inner_lag_s': 0.02}
"""Position-controller parameters over an autopilot, for any controller. There the loop sits on
the autopilot's attitude loop and on the latency of the link and the graph (odometry stamp to
setpoint at the bridge: 14-20 ms median, 60-120 ms peaks on this 2-core machine).
``predict_lag_s``: the loop runs on the state predicted (``core.predictor``) for when its
setpoint takes effect, the odometry's measured age plus this dead time of the autopilot's
attitude loop under the body-rate feed-forward (10 ms measured on ArduPilot SITL, plus the
link). Without it the adaptive loop went into growing oscillations on a loaded machine
(docs/mavlink.md, "Latency and prediction"). ``schedule.inner_lag_s``: the inner loop is the
autopilot's, not ours, so the position gains are scheduled from its declared lag
(core/schedule.py), not from the nominal vehicle's rotors; the same 20 ms (10 ms measured, no
first-order lag) is under the reference's 45 ms, so the gains run as configured."""


class NodeSpec(NamedTuple):
    """One node: its name (= the ``ros2 run`` executable) and module in quad_fntsmc.nodes."""

    name: str
    module: str


NODES = (
    NodeSpec('trajectory', 'trajectory_node'),
    NodeSpec('position_controller', 'position_controller_node'),
    NodeSpec('attitude_controller', 'attitude_controller_node'),
    NodeSpec('plant', 'plant_node'),
)
"""Every node of the package, in start order (the plant last: in lockstep it starts stepping as
soon as the controllers answer)."""


@dataclass(frozen=True)
class Graph:
    """One run of the graph.

    Attributes:
        scenario: named scenario providing the defaults (None: the params file's values).
        controller: controller of both loops (``fntsmc_rbfnn``, ``fntsmc``, ``pid``, ``se3``).
        lockstep: step on messages (sim backend only).
        backend: ``sim`` or ``mavlink``; level: ``wrench``, ``attitude`` or ``rates``.
        duration_s: the plant stops after this sim time [s] (0 = never).
        use_sim_time: rclpy sim-time clocks in every node but the plant.
        trajectory_kind: the trajectory kind (default: the scenario's; beats a ``kind`` in the
            params file).
        wait_subscribers: lockstep: the plant holds step 0 until ``ground_truth/odom`` has this
            many subscribers (a monitor that must see every step).
        plant: further plant parameters (e.g. the MAVLink backend's ``mavlink.url``).
        controllers: further parameters of both controller nodes.
        stream_rate_hz: ``mavlink``: the autopilot's position/attitude stream rate [Hz], the
            rate of the loops above it.
    """

    scenario: Optional[str] = None
    controller: str = 'fntsmc_rbfnn'
    lockstep: bool = False
    backend: str = 'sim'
    level: str = 'wrench'
    duration_s: float = 0.0
    use_sim_time: bool = False
    trajectory_kind: Optional[str] = None
    wait_subscribers: int = 0
    plant: Mapping = field(default_factory=dict)
    controllers: Mapping = field(default_factory=dict)
    stream_rate_hz: float = 50.0

    def __post_init__(self):
        """Refuse a level that no node graph has."""
        if self.level not in LEVELS:
            from quad_fntsmc.errors import ConfigError
            msg = f'level: {self.level!r} is not one of {list(LEVELS)}'
            raise ConfigError(msg)

    def nodes(self):
        """The NodeSpecs that run for this level, in start order."""
        return tuple(n for n in NODES if n.name != 'attitude_controller' or
                     self.level != 'attitude')

    def parameters(self, node):
        """The parameters ``node`` is started with (beating the params file)."""
        p = {'lockstep': self.lockstep, 'use_sim_time': self.use_sim_time}
        if self.scenario:
            p['scenario'] = self.scenario
        autopilot = self.backend == 'mavlink'
        if node == 'trajectory' and (self.trajectory_kind or self.scenario):
            p['kind'] = self.trajectory_kind or _scenario_kind(self.scenario)
        if node == 'trajectory' and autopilot:
            p.update({'rate_hz': float(self.stream_rate_hz), 'start_on_request': True,
                      'anchor': 'odom'})
        if node in ('position_controller', 'attitude_controller'):
            p['controller'] = self.controller
            if autopilot:
                p.update({'rate_hz': float(self.stream_rate_hz), 'trigger': 'odom'})
                if node == 'position_controller':
                    p.update(AUTOPILOT_POSITION_PARAMS)
            p.update(self.controllers)
        if node == 'attitude_controller':
            p['output'] = 'rates' if self.level == 'rates' else 'wrench'
        if node == 'plant':
            p.update({'use_sim_time': False, 'backend': self.backend, 'level': self.level})
            if self.backend == 'sim':
                p.update({'duration_s': float(self.duration_s), 'exit_on_finish': False,
                          # real time: every node on the wall clock
                          'publish_clock': self.lockstep,
                          'lockstep_wait_subscribers': int(self.wait_subscribers)})
            else:
                p['mavlink.stream_rate_hz'] = float(self.stream_rate_hz)
            p.update(self.plant)
        return p


def _scenario_kind(name):
    from quad_fntsmc.core.scenarios import get_scenario
    return get_scenario(name).trajectory_kind
