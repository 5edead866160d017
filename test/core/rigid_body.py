"""Helpers of the baseline-controller unit tests: gain files and a tiny rigid-body plant.

The plant has ideal thrust along body +z and ideal torque, RK4; no rotors, no drag: the tests
that use it depend only on the controller under test.
"""

from pathlib import Path

import numpy as np
import yaml

from quad_fntsmc.core import layout as L
from quad_fntsmc.core.mathutil import quat_to_rot

CONFIG_DIR = Path(__file__).resolve().parents[2] / 'config'


def gain_defaults(name):
    """The default gains of ``config/gains_<name>.yaml`` (a fresh mapping every call)."""
    with open(CONFIG_DIR / f'gains_{name}.yaml', encoding='utf-8') as fh:
        return yaml.safe_load(fh)


def merged_gains(name, over=None):
    """Defaults of ``name`` with ``{half: {group: {gain: value}}}`` overrides applied."""
    g = gain_defaults(name)
    for half, groups in (over or {}).items():
        for grp, vals in groups.items():
            g[half][grp].update(vals)
    return g


def packed(module, name, vehicle, over=None):
    """(position params, attitude params) of a controller module with merged gains."""
    g = merged_gains(name, over)
    return (module.pack_position(g['position'], vehicle),
            module.pack_attitude(g['attitude'], vehicle))


def _deriv(x, f, tau, veh, dist_acc):
    q, w = x[6:10], x[10:13]
    r = np.empty((3, 3))
    quat_to_rot(q, r)
    j = np.array(veh.inertia)
    xd = np.zeros(13)
    xd[0:3] = x[3:6]
    xd[3:6] = f / veh.mass * r[:, 2] - np.array([0.0, 0.0, veh.gravity]) + dist_acc
    qx, qy, qz, qw = q
    wx, wy, wz = w
    xd[6] = 0.5 * (qw * wx + qy * wz - qz * wy)
    xd[7] = 0.5 * (qw * wy + qz * wx - qx * wz)
    xd[8] = 0.5 * (qw * wz + qx * wy - qy * wx)
    xd[9] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    xd[10:13] = (tau - np.cross(w, j * w)) / j
    return xd


def rk4(x, dt, f, tau, veh, dist_acc):
    k1 = _deriv(x, f, tau, veh, dist_acc)
    k2 = _deriv(x + 0.5 * dt * k1, f, tau, veh, dist_acc)
    k3 = _deriv(x + 0.5 * dt * k2, f, tau, veh, dist_acc)
    k4 = _deriv(x + dt * k3, f, tau, veh, dist_acc)
    xn = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    xn[6:10] /= np.linalg.norm(xn[6:10])
    return xn


def hover_ref(p=(0.0, 0.0, 1.0), yaw=0.0):
    ref = np.zeros(L.REF_SIZE)
    ref[L.RP] = p
    ref[L.RYAW] = yaw
    return ref
