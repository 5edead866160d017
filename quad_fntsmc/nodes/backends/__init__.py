"""Plant backends: the typed seam between the ``plant`` node and what it drives.

A backend is a simulator (``sim``: stepped, lockstep possible, owns ``/clock``, has ground truth)
or a bridge to an autopilot (``mavlink``: streaming, real time only). Each declares what it can
do in :class:`Capabilities`; the plant node refuses a command level or lockstep that the chosen
backend does not have, with the reason, before anything starts.

The plant node is a thin bridge: it subscribes the command topic of the chosen :class:`Level`,
decodes it (counting malformed and non-finite messages), hands each command to
:meth:`Backend.command`, and publishes what the backend reports through the :class:`PlantPort`
(odometry, status) plus diagnostics. Everything specific to one backend (a stepped simulator's
lockstep handshake, ``/clock``, ground truth; an autopilot's link, modes and failsafes) lives on
its side of the seam.
"""

import enum
import importlib
from dataclasses import dataclass
from typing import Mapping, NamedTuple, Protocol, Union

import numpy as np

from quad_fntsmc.core.types import AttitudeSetpoint
from quad_fntsmc.errors import ConfigError


class Level(str, enum.Enum):
    """What the plant is commanded with (the loops above it run in the graph)."""

    WRENCH = 'wrench'       # collective thrust [N] + body torque [N m] (attitude_controller)
    ATTITUDE = 'attitude'   # attitude + thrust [N] + body-rate feed-forward (position_controller)
    RATES = 'rates'         # body rates [rad/s] + thrust [N] (attitude_controller, rates output)


class Wrench(NamedTuple):
    """A ``wrench``-level command: collective thrust [N] along body +z, torque (3,) [N m] FLU."""

    thrust: float
    torque: np.ndarray


Command = Union[Wrench, AttitudeSetpoint]
"""A command of one level: :class:`Wrench`, or an AttitudeSetpoint (``attitude``: q_d, thrust,
body-rate feed-forward; ``rates``: body_rate is the commanded rate, thrust the thrust)."""


@dataclass(frozen=True)
class Capabilities:
    """What a backend can do.

    Attributes:
        levels: the command levels it accepts.
        stepped: it advances on commands (lockstep possible); False: it streams in real time.
        owns_clock: it can drive ``/clock`` (sim time).
        ground_truth: it knows the true state (``ground_truth/odom``).
    """

    levels: frozenset
    stepped: bool
    owns_clock: bool
    ground_truth: bool


@dataclass(frozen=True)
class Report:
    """A backend's part of the plant's diagnostics: level (``diagnostics.OK/WARN/ERROR``), a
    short state message and key/value figures."""

    level: int
    message: str
    values: Mapping


class PlantPort(Protocol):
    """What the plant node offers its backend."""

    def publish_odometry(self, x, stamp_ns: int) -> bool:
        """Publish ``odom`` for state array ``x`` (core.layout P, V world ENU, Q, W body FLU) at
        ``stamp_ns``; False (and nothing sent) when a value is not finite."""

    def publish_status(self, values: Mapping) -> None:
        """Publish the vehicle status (``~/status``: armed, mode, landed, estimator validity)."""


class Backend(Protocol):
    """The contract every plant backend fulfils (see the module docstring)."""

    name: str
    capabilities: Capabilities

    def configure(self, port: PlantPort, level: Level) -> None:
        """Connect / set up, then start reporting through ``port``; ConfigError or LinkError
        with the reason when that is impossible (never blocks past its own timeout)."""

    def command(self, stamp_ns: int, command: Command, hold_ns: int) -> None:
        """A command of the configured level stamped ``stamp_ns`` that stands ``hold_ns``
        after its stamp (0: this step only)."""

    def noise_variances(self) -> tuple:
        """(pose variances (6,), twist variances (6,)) for the odometry covariance."""

    def report(self) -> Report:
        """The backend's diagnostics."""

    def shutdown(self) -> None:
        """Stop whatever runs (threads, streams); idempotent."""


BACKENDS = {'sim': 'quad_fntsmc.nodes.backends.sim:SimBackend',
            'mavlink': 'quad_fntsmc.nodes.backends.mavlink:MavlinkBackend'}
"""Backend name -> ``module:class``, imported on use (pymavlink only for ``mavlink``). The class
is constructed as ``cls(node, scenario)`` (declaring its parameters) and has a class attribute
``capabilities``."""


def backend_class(name):
    """The backend class called ``name``; ConfigError for an unknown one or a missing library."""
    target = BACKENDS.get(name)
    if target is None:
        msg = f'backend: {name!r} is not one of {sorted(BACKENDS)}'
        raise ConfigError(msg)
    module, _, cls = target.partition(':')
    try:
        return getattr(importlib.import_module(module), cls)
    except ImportError as exc:
        msg = f'backend: {name!r} needs {exc.name} ({exc}); install the extra: pip install ' \
              f'"quad_fntsmc[{name}]"'
        raise ConfigError(msg) from None


def check_capabilities(name, caps, level, lockstep):
    """Refuse (ConfigError with the reason) a level or lockstep the backend does not have."""
    if level not in caps.levels:
        have = ', '.join(sorted(lv.value for lv in caps.levels))
        msg = f'level: backend {name!r} does not accept {level.value!r} commands (it has: {have})'
        raise ConfigError(msg)
    if lockstep and not caps.stepped:
        msg = (f'lockstep: backend {name!r} streams in real time (an autopilot cannot be '
               'stepped); set lockstep: false')
        raise ConfigError(msg)


def parse_level(value):
    """The :class:`Level` called ``value``; ConfigError listing the levels otherwise."""
    try:
        return Level(value)
    except ValueError:
        msg = f'level: {value!r} is not one of {[lv.value for lv in Level]}'
        raise ConfigError(msg) from None

