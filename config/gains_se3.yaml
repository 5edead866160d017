# Default gains of the geometric SE(3) baseline (quad_fntsmc/core/se3.py; Lee, Leok & McClamroch,
# "Geometric tracking control of a quadrotor UAV on SE(3)", CDC 2010).
# The ONLY place these defaults live. Structure: {half: {group: {gain: value}}}.
# Gains are per unit mass / inertia: the paper's kx = 16 m, kv = 5.6 m (m = 4.34 kg) give
# kx = 16 s^-2, kv = 5.6 s^-1; its kR = 8.81, kW = 2.54 with J = diag(0.0820, 0.0845, 0.1377)
# give kR/J, kW/J per axis. Tags: [paper] = paper value scaled; [tuned] = changed after closed-loop
# runs on the default 1.5 kg vehicle, reason given; [ours] = not in the paper.
position:
  position:
    kx: 30.0             # [1/s^2] paper 16 m / m = 16 -> 30 [tuned]: sweep kx {16..64}; kx >= 50 limit-
                         # cycles at the thrust limit in figure8_wind (+30 % mass), 36 is best but close to it
    kv: 8.0              # [1/s] paper 5.6 m / m = 5.6 -> 8 [tuned]: keeps the paper's damping ~0.7
    omega_ff: 1          # [-] W_d, Wdot_d from flatness (reference jerk/snap) [ours]
  limits:
    tilt_max_deg: 45.0   # [deg] feasibility clamp, same as the PID baseline [ours]
    thrust_min: 0.12     # [-] of max thrust [ours]
    thrust_max: 0.9      # [-] of max thrust, torque headroom [ours]
  schedule:                      # gains scheduled from the vehicle (core/schedule.py, docs/scheduling.md)
    enabled: 1                   # [-] 1: scale the bandwidth gains by r_p, 0: use them as written
    inner_lag_s: 0.0             # [s] inner-loop lag; 0 = our attitude loop on this vehicle (r_p = r_a), else declared (an autopilot's): r_p = min(1, 0.045 / inner_lag_s)
attitude:
  attitude:
    k_r: [400.0, 400.0, 240.0]     # [1/s^2] paper 8.81 / J = (107.4, 104.3, 64.0) -> [tuned]: the paper's
                                   # pair has damping 1.5 and a slow pole at 4 rad/s (slower than the
                                   # position loop): 0.19 rad attitude lag on the circle without feed-
                                   # forward. Now w_n = 20 rad/s (yaw 15.5), damping 1; yaw keeps the
                                   # paper's 0.6 ratio
    k_w: [40.0, 40.0, 30.98]       # [1/s] paper 2.54 / J = (31.0, 30.1, 18.4) -> 2 sqrt(k_r) [tuned]
    torque_limit: 1.0    # [-] of VehicleParams.torque_max() [ours]
  schedule:                      # gains scheduled from the vehicle and the rate (core/schedule.py, docs/scheduling.md)
    enabled: 1                   # [-] 1: scale the bandwidth gains by r_a, 0: use them as written
    phase_margin_deg: 25.0       # [deg] of the linearised roll/pitch loop over the mean rotor time constant + 1.5 periods; the reference keeps r_a = 1 (26-36 deg at 250-1000 Hz)
