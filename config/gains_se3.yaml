# Default gains of the geometric SE(3) baseline (quad_fntsmc/core/se3.py; Lee, Leok & McClamroch,
# "Geometric tracking control of a quadrotor UAV on SE(3)", CDC 2010).
# The ONLY place these defaults live. Structure: {half: {group: {gain: value}}}.
# Gains are per unit mass / inertia: the paper's kx = 16 m, kv = 5.6 m (m = 4.34 kg) give
# kx = 16 s^-2, kv = 5.6 s^-1; its kR = 8.81, kW = 2.54 with J = diag(0.0820, 0.0845, 0.1377)
# give kR/J, kW/J per axis. Tags: [paper] = paper value scaled; [tuned] = changed after closed-loop
# runs on the default 1.5 kg vehicle, reason given; [ours] = not in the paper.
position:
  position:
    kx: 16.0             # [1/s^2] 16 m / m [paper]
    kv: 5.6              # [1/s] 5.6 m / m [paper]
    omega_ff: 1          # [-] W_d, Wdot_d from flatness (reference jerk/snap) [ours]
  limits:
    tilt_max_deg: 45.0   # [deg] feasibility clamp, same as the PID baseline [ours]
    thrust_min: 0.12     # [-] of max thrust [ours]
    thrust_max: 0.9      # [-] of max thrust, torque headroom [ours]
attitude:
  attitude:
    k_r: [107.44, 104.26, 63.98]   # [1/s^2] 8.81 / (0.0820, 0.0845, 0.1377) [paper]
    k_w: [30.98, 30.06, 18.45]     # [1/s] 2.54 / (0.0820, 0.0845, 0.1377) [paper]
    torque_limit: 1.0    # [-] of VehicleParams.torque_max() [ours]
