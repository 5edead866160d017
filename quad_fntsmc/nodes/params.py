"""Parameter plumbing: descriptors with units and ranges, and controller gains as parameters.

``declare(node, name, default, description, ...)`` declares one parameter with a
``ParameterDescriptor`` (ranges only on scalars, as rclpy applies them). ``GainParameters`` binds a
core controller half (``.groups``, ``.gains``, ``.validate``, ``.set_gains``) to parameters named
``<group>.<gain>``: the on-set callback builds the complete candidate mapping from the request
and validates it as a whole through the core (cross-constraints included); the post-set callback
applies it atomically. The callbacks are registered *before* declaring, so an out-of-range value
in the params file fails the node at start-up with the parameter's name (rclpy ``node.py``:
``declare_parameters`` runs the on-set callbacks once per parameter; pre-set callbacks are not run).
"""

import math

import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

from quad_fntsmc.errors import ConfigError

_BIG = 1e12


def descriptor(description, low=None, high=None, read_only=False, integer=False,
               dynamic_typing=False):
    """A ParameterDescriptor; a scalar range when both ``low`` and ``high`` are given."""
    d = ParameterDescriptor(description=description, read_only=read_only,
                            dynamic_typing=dynamic_typing)
    if low is not None and high is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(math.ceil(low)),
                                            to_value=int(min(math.floor(high), 2 ** 62)), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(max(low, -_BIG)),
                                                         to_value=float(min(high, _BIG)),
                                                         step=0.0)]
    return d


def declare(node, name, default, description, low=None, high=None, read_only=False):
    """Declare one parameter and return its value (ranges apply to int/float scalars)."""
    integer = isinstance(default, int) and not isinstance(default, bool)
    node.declare_parameter(name, default,
                           descriptor(description, low, high, read_only, integer))
    return node.get_parameter(name).value


def as_python(value):
    """A parameter value as a plain float / list of floats for the core (arrays -> ndarray)."""
    if isinstance(value, (list, tuple)) or hasattr(value, 'typecode'):
        return np.asarray(list(value), dtype=np.float64)
    return value


def gain_to_parameter_value(value):
    """A core gain (float or ndarray) as a parameter default (float or list of floats)."""
    if isinstance(value, np.ndarray):
        return [float(v) for v in value]
    return float(value)


def _is_number_like(value):
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return False
    if isinstance(value, (int, float)):
        return True
    try:
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    except TypeError:
        return False


class GainParameters:
    """Expose a core controller half's gains as parameters ``<group>.<gain>``.

    After construction ``controller.gains`` equals the declared parameter values (defaults from
    the core's YAML, overridden by the params file). Run-time changes go through
    ``validate``/``set_gains`` of the controller as one atomic set.
    """

    def __init__(self, node, controller):
        self._node = node
        self._ctrl = controller
        gains_for = declare(node, 'gains_for', '', 'controller the <group>.<gain> entries of the '
                            "params file were written for ('' = the running one); for another "
                            'controller they are ignored (its core defaults apply)',
                            read_only=True)
        self._use_file = gains_for in ('', controller.name)
        if not self._use_file:
            node.get_logger().warning(
                f"params file gains are for {gains_for!r}, controller is {controller.name!r}: "
                'using the core defaults of the running controller')
        self._names = {}
        for gname, group in controller.groups.items():
            for spec in group.specs:
                self._names[f'{gname}.{spec.name}'] = (gname, spec)
        self._pending = None
        self._declaring = True
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        self._declare_all()
        self._declaring = False

    @property
    def names(self):
        """The parameter names, ``<group>.<gain>``."""
        return sorted(self._names)

    def _declare_all(self):
        gains = self._ctrl.gains
        for pname, (gname, spec) in self._names.items():
            text = f'{spec.description}; allowed {spec.interval()}'
            if spec.size > 1:
                text += f', {spec.size} values'
            scalar = spec.size == 1
            desc = descriptor(text, spec.low if scalar else None, spec.high if scalar else None,
                              integer=spec.integer, dynamic_typing=True)
            default = gain_to_parameter_value(gains[gname][spec.name])
            if spec.integer:
                default = int(round(default))
            self._node.declare_parameter(pname, default, desc,
                                         ignore_override=not self._use_file)
        # the per-parameter checks ran during declaration; now the whole set (cross-checks)
        candidate = {g: dict(v) for g, v in self._ctrl.gains.items()}
        for pname, (gname, spec) in self._names.items():
            candidate[gname][spec.name] = as_python(self._node.get_parameter(pname).value)
        try:
            self._ctrl.set_gains(candidate)
        except ConfigError as exc:
            msg = f'gain parameters rejected: {exc}'
            raise ConfigError(msg) from None

    def _candidate(self, params):
        candidate = {g: dict(v) for g, v in self._ctrl.gains.items()}
        for p in params:
            gname, spec = self._names[p.name]
            if p.type_ == Parameter.Type.NOT_SET or not _is_number_like(p.value):
                msg = f'{p.name}: {p.value!r} is not a number'
                raise ConfigError(msg)
            candidate[gname][spec.name] = spec.coerce(gname, as_python(p.value))
        return candidate

    def _on_set(self, params):
        mine = [p for p in params if p.name in self._names]
        if not mine:
            return SetParametersResult(successful=True)
        try:
            candidate = self._candidate(mine)
            if self._declaring:
                # one parameter at a time during declaration: range checks only, cross-checks
                # once everything is declared (a file may change two coupled gains together)
                return SetParametersResult(successful=True)
            valid = self._ctrl.validate(candidate)
            for p in mine:
                gname, spec = self._names[p.name]
                if not np.allclose(valid[gname][spec.name], candidate[gname][spec.name]):
                    msg = f'{p.name}: fixed by controller {self._ctrl.name!r}'
                    raise ConfigError(msg)
        except ConfigError as exc:
            names = ', '.join(p.name for p in mine)
            return SetParametersResult(successful=False, reason=f'rejected [{names}]: {exc}')
        self._pending = valid
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        if self._pending is not None and any(p.name in self._names for p in params):
            self._ctrl.set_gains(self._pending)
            self._pending = None
            names = ', '.join(p.name for p in params if p.name in self._names)
            self._node.get_logger().info(f'gains updated: {names}')


def warn_unknown_overrides(node):
    """Log every params-file entry this node did not declare (a typo must not pass silently)."""
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    unknown = sorted(n for n in overrides if not node.has_parameter(n))
    if node.has_parameter('gains_for') and node.get_parameter('gains_for').value:
        unknown = [n for n in unknown if '.' not in n]   # another controller's gain file
    if unknown:
        node.get_logger().warning(f'ignoring unknown parameter(s) {unknown}')
    return unknown


class Settings:
    """Plain run-time settings: declared with ranges, mirrored as attributes on every change.

    ``specs`` are ``(name, default, description, low, high)``; the attribute is the name with
    dots replaced by underscores.
    """

    def __init__(self, node, specs, read_only=False):
        self._attrs = {}
        for name, default, text, low, high in specs:
            attr = name.replace('.', '_')
            self._attrs[name] = attr
            setattr(self, attr, declare(node, name, default, text, low, high, read_only))
        node.add_post_set_parameters_callback(self._post_set)

    def _post_set(self, params):
        for p in params:
            if p.name in self._attrs:
                setattr(self, self._attrs[p.name], p.value)


def _same(a, b):
    """Parameter value ``a`` equals the default ``b`` (a number or a list of numbers)."""
    try:
        return bool(np.array_equal(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=float)))
    except (TypeError, ValueError):
        return False


def declare_vehicle(node, default, prefix='vehicle'):
    """Declare ``<prefix>.<field>`` (read-only) for every VehicleParams field; return the vehicle.

    ``default`` (a VehicleParams) gives the defaults, e.g. a scenario's vehicle. Drag and rotor
    inertia that the params file leaves at the default follow a changed mass or arm length
    (``VehicleParams.with_given``), as they do in the core.
    """
    from quad_fntsmc.core.vehicle import SCALAR_RANGES, VECTOR_RANGES
    values = {}
    defaults = default.to_mapping()
    for name, value in defaults.items():
        info = SCALAR_RANGES.get(name) or VECTOR_RANGES.get(name)
        text = f'{prefix} (VehicleParams.{name}): {info[-1] if info else name}'
        if isinstance(value, list):
            node.declare_parameter(f'{prefix}.{name}', [float(v) for v in value],
                                   descriptor(text, read_only=True, dynamic_typing=True))
        else:
            lo, hi = (info[0], info[1]) if info else (None, None)
            node.declare_parameter(f'{prefix}.{name}', float(value),
                                   descriptor(text, lo, hi, read_only=True, dynamic_typing=True))
        raw = node.get_parameter(f'{prefix}.{name}').value
        values[name] = as_python(raw) if isinstance(raw, (list, tuple)) or hasattr(
            raw, 'typecode') else float(raw)
    given = {k: v for k, v in values.items() if not _same(v, defaults[k])}
    try:
        return default.with_given(given)
    except ConfigError as exc:
        msg = f'{prefix}.*: {exc}'
        raise ConfigError(msg) from None
