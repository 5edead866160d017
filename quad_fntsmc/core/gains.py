"""Gain schemas: one declaration per gain (shape, range, unit, meaning), used everywhere.

The core validates gain mappings against these specs (:func:`validate_gains`); the ROS nodes build
their ``ParameterDescriptor``s from the same specs, so a range is written once. Cross-constraints
between gains of one group live in the group's ``check`` function. Default *values* are not
here: they live in ``config/gains_<controller>.yaml`` only (loaded by ``core/controllers.py``).
"""

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping, Optional, Sequence

import numpy as np

from quad_fntsmc.errors import ConfigError


@dataclass(frozen=True)
class GainSpec:
    """One gain: ``size`` values (1 = scalar), each in the interval from ``low`` to ``high``.

    ``low_open``/``high_open`` make that end of the interval open. ``integer`` gains are rounded
    whole numbers (e.g. a node count).
    """

    name: str
    low: float
    high: float
    description: str
    size: int = 1
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def interval(self):
        """The allowed interval as text, e.g. ``(0.5, 1)``."""
        lo = '(' if self.low_open else '['
        hi = ')' if self.high_open else ']'
        return f'{lo}{self.low:g}, {self.high:g}{hi}'

    def coerce(self, group, value):
        """Return the value as a float array of ``size`` (or a float), or raise ConfigError."""
        where = f'{group}.{self.name}' if group else self.name
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            msg = f'{where}: {value!r} is not a number (allowed {self.interval()})'
            raise ConfigError(msg) from None
        if arr.ndim == 0 and self.size > 1:
            arr = np.full(self.size, float(arr))
        if (self.size == 1 and arr.size != 1) or (self.size > 1 and arr.shape != (self.size,)):
            msg = f'{where}: expected {self.size} value(s), got {arr.size}'
            raise ConfigError(msg)
        for v in arr.ravel():
            bad = not math.isfinite(v)
            bad = bad or v < self.low or v > self.high
            bad = bad or (self.low_open and v == self.low) or (self.high_open and v == self.high)
            bad = bad or (self.integer and v != round(v))
            if bad:
                kind = 'whole number' if self.integer else 'value'
                msg = f'{where}: {float(v):g} is outside the allowed {kind} range {self.interval()}'
                raise ConfigError(msg)
        return float(arr.ravel()[0]) if self.size == 1 else arr


@dataclass(frozen=True)
class GainGroup:
    """A named group of gains (e.g. the position FNTSMC) with an optional cross-check.

    ``check(values)`` receives the coerced mapping and raises ConfigError naming the gains involved.
    """

    name: str
    specs: Sequence[GainSpec]
    check: Optional[Callable[[Mapping[str, object]], None]] = field(default=None)

    def validate(self, values):
        """Return ``values`` (a complete mapping of this group) coerced and cross-checked.

        Unknown or missing names raise ConfigError: a typo in a gain file must not be silently
        ignored, and there are no hidden defaults.
        """
        values = dict(values or {})
        known = {s.name: s for s in self.specs}
        unknown = sorted(set(values) - set(known))
        if unknown:
            msg = f'{self.name}: unknown gain(s) {unknown}; known: {sorted(known)}'
            raise ConfigError(msg)
        missing = sorted(set(known) - set(values))
        if missing:
            msg = f'{self.name}: missing gain(s) {missing}'
            raise ConfigError(msg)
        out = {}
        for name, spec in known.items():
            out[name] = spec.coerce(self.name, values[name])
        if self.check is not None:
            self.check(out)
        return out


def validate_gains(groups, values):
    """Validate a nested mapping ``{group: {gain: value}}`` against ``groups`` (name -> GainGroup).

    ``values`` must be complete (merge overrides onto the YAML defaults first). Returns the coerced
    mapping; raises ConfigError on the first problem.
    """
    values = dict(values or {})
    unknown = sorted(set(values) - set(groups))
    if unknown:
        msg = f'unknown gain group(s) {unknown}; known: {sorted(groups)}'
        raise ConfigError(msg)
    return {name: grp.validate(values.get(name)) for name, grp in groups.items()}
