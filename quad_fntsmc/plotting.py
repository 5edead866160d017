"""Figures of a simulated or recorded flight (matplotlib, no display needed)."""

import numpy as np


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_flight(log, path, title=''):
    """Write a 2x2 figure of one flight to ``path`` (PNG).

    Panels: 3-D path against the reference; position error norm over time (log scale); thrust
    and torques; the position network's estimate against the true lumped disturbance
    (measured acceleration minus the virtual control), per axis.
    """
    plt = _pyplot()
    t = np.asarray(log['t'])
    pos, ref = np.asarray(log['position']), np.asarray(log['position_ref'])
    fig = plt.figure(figsize=(13, 9))
    fig.suptitle(title)
    ax = fig.add_subplot(2, 2, 1, projection='3d')
    ax.plot(*ref.T, 'k--', lw=1, label='reference')
    ax.plot(*pos.T, 'C0', lw=1.2, label='vehicle')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.legend(loc='upper left')
    ax = fig.add_subplot(2, 2, 2)
    err = np.linalg.norm(pos - ref, axis=1)
    ax.semilogy(t, np.maximum(err, 1e-6), 'C0')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('|position error| [m]')
    ax.grid(True, which='both', alpha=0.3)
    ax = fig.add_subplot(2, 2, 3)
    ax.plot(t, log['thrust'], 'k', lw=1, label='thrust [N]')
    ax2 = ax.twinx()
    for i, name in enumerate(('x', 'y', 'z')):
        ax2.plot(t, np.asarray(log['torque'])[:, i], f'C{i + 1}', lw=0.8, label=f'torque {name}')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('thrust [N]')
    ax2.set_ylabel('torque [N m]')
    ax.legend(loc='upper left')
    ax2.legend(loc='upper right')
    ax = fig.add_subplot(2, 2, 4)
    fhat = np.asarray(log.get('fhat_position', np.zeros_like(pos)))
    true = np.asarray(log.get('disturbance_position', np.full_like(pos, np.nan)))
    for i, name in enumerate(('x', 'y', 'z')):
        ax.plot(t, true[:, i], f'C{i}', lw=0.6, alpha=0.5, label=f'true {name}')
        ax.plot(t, fhat[:, i], f'C{i}', lw=1.4, label=f'estimate {name}')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('lumped position disturbance [m/s^2]')
    ax.legend(ncol=3, fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
