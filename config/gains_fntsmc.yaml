# Default gains of the FNTSMC (+RBFNN) controller (quad_fntsmc/core/fntsmc.py).
# The ONLY place the defaults live. Structure: {half: {group: {gain: value}}}.
# 3-vectors are per axis: position [x, y, z], attitude [roll, pitch, yaw].
# Gains are per unit mass / inertia (m/s^2, rad/s^2), so they fit any 0.3-3 kg vehicle with T/W >= 2.
# Controller "fntsmc" = these values with rbfnn.enabled: 0 in both halves (fntsmc.VARIANT_OVERRIDES).
# Source tags: [5.2] = design/algorithm.md table 5.2; [tuned] = changed after closed-loop runs.
position:
  fntsmc:
    alpha: [0.7142857142857143, 0.7142857142857143, 0.7142857142857143]  # [-] 5/7, must be in (0.5, 1) [5.2]
    beta: [1.5, 1.5, 1.5]        # [m^(1-alpha)/s] manifold gain, eq. (8) [5.2]
    sigma: [0.05, 0.05, 0.05]    # [m] C1 patch half-width, eq. (9) [5.2]
    k1: [2.0, 2.0, 2.0]          # [1/s] linear reaching gain [5.2]
    k2: [1.0, 1.0, 1.0]          # [(m/s)^(1-rho)/s] power reaching gain [5.2]
    rho: [0.8, 0.8, 0.8]         # [-] reaching exponent [tuned: 0.5 (5.2) makes the discrete-time s^[rho] term limit-cycle at 500 Hz: ~25x the torque TV of rho 0.8 on figure8, same RMSE]
    k_s: [0.0, 0.0, 0.0]         # [m/s^2] robust tanh term, off (hurts with noise) [5.2]
    eps_b: [0.05, 0.05, 0.05]    # [m/s] tanh boundary layer (unused while k_s = 0) [5.2]
  rbfnn:
    enabled: 1                   # [-] 1 = fntsmc_rbfnn, 0 = fntsmc
    nodes: 5                     # [-] Gaussian nodes per channel [5.2]
    width: 1.0                   # [-] node width b on normalised inputs [5.2]
    scale_e: [1.0, 1.0, 1.0]     # [m] input scale c1 [5.2]
    scale_edot: [1.0, 1.0, 1.0]  # [m/s] input scale c2 [5.2]
    gamma: [20.0, 20.0, 20.0]    # [(m/s^2)/(m/s)/s] learning rate [5.2]
    sigma_w: [0.05, 0.05, 0.05]  # [1/s] sigma-modification leakage [5.2]
    w_max: [30.0, 30.0, 30.0]    # [m/s^2] weight norm bound [5.2]
    s_norm: [0.5, 0.5, 0.5]      # [m/s] normalised adaptation (fntsmc.py doc) [tuned: 0.1 cannot learn the mass error, none lets 20 % of figure8_wind MC runs fly away]
  rate_feedforward:
    enabled: 1                   # [-] 1: SP_W = body rate of the commanded attitude (for an autopilot's attitude loop), 0: SP_W = 0
    tau: 0.03                    # [s] low-pass of that rate (exact first order) [PROPOSED: 3 periods of the 100 Hz position loop smooth the differentiated q_d; the 30 ms lag is under a third of the 0.1 s attitude-P time constant (1/MC_ROLL_P) it feeds]
  limits:
    tilt_max: 0.6108652381980153 # [rad] 35 deg [5.2]
    thrust_min: 0.15             # [-] of nominal max thrust (~0.3 g specific thrust at T/W 2) [5.2]
    thrust_max: 0.9              # [-] of nominal max thrust (headroom for torque) [PROPOSED]
  schedule:                      # gains scheduled from the vehicle (core/schedule.py, docs/scheduling.md)
    enabled: 1                   # [-] 1: scale the bandwidth gains by r_p, 0: use them as written
    inner_lag_s: 0.0             # [s] inner-loop lag; 0 = our attitude loop on this vehicle (r_p = r_a), else declared (an autopilot's): r_p = min(1, 0.045 / inner_lag_s)
attitude:
  fntsmc:
    alpha: [0.7142857142857143, 0.7142857142857143, 0.7142857142857143]  # [-] 5/7 [5.2]
    beta: [8.0, 8.0, 8.0]        # [rad^(1-alpha)/s] manifold gain [5.2]
    sigma: [0.02, 0.02, 0.02]    # [rad] C1 patch half-width [5.2]
    k1: [15.0, 15.0, 15.0]       # [1/s] linear reaching gain [5.2]
    k2: [5.0, 5.0, 5.0]          # [(rad/s)^(1-rho)/s] power reaching gain [5.2]
    rho: [0.8, 0.8, 0.8]         # [-] reaching exponent [tuned: 0.5 (5.2) makes the discrete-time s^[rho] term limit-cycle at 500 Hz: ~25x the torque TV of rho 0.8 on figure8, same RMSE]
    k_s: [0.0, 0.0, 0.0]         # [rad/s^2] robust tanh term, off [5.2]
    eps_b: [0.05, 0.05, 0.05]    # [rad/s] tanh boundary layer [5.2]
  rbfnn:
    enabled: 1                   # [-]
    nodes: 5                     # [-] [5.2]
    width: 1.0                   # [-] [5.2]
    scale_e: [0.3, 0.3, 0.3]     # [rad] input scale c1 [5.2]
    scale_edot: [1.0, 1.0, 1.0]  # [rad/s] input scale c2 [5.2]
    gamma: [200.0, 200.0, 200.0] # [(rad/s^2)/(rad/s)/s] learning rate [5.2]
    sigma_w: [0.05, 0.05, 0.05]  # [1/s] leakage [5.2]
    w_max: [300.0, 300.0, 300.0] # [rad/s^2] weight norm bound [5.2]
    s_norm: [0.5, 0.5, 0.5]      # [rad/s] normalised adaptation [tuned with the position value]
  command_filter:
    omega_n: 40.0                # [rad/s] Theta_d filter natural frequency [5.2]
    zeta: 0.9                    # [-] [5.2]
    ff_scale: 0.25               # [-] Theta_d_ddot feed-forward scale, P5 [tuned: 1.0 doubles torque TV under helix_noise sensor noise (560 vs 238 N m/s), position RMSE unchanged]
  limits:
    torque: [1.0, 1.0, 1.0]      # [-] of VehicleParams.torque_max() per axis [PROPOSED]
  rate_output:                   # rates output (attitude_rates_step, for an autopilot's rate loop); kappa1 = (2 - alpha) sigma^(alpha-1) = 3.93156 rad^(alpha-1) at alpha 5/7, sigma 0.02
    beta: [2.5435221812956046, 2.5435221812956046, 0.7121862107627692]  # [rad^(1-alpha)/s] beta kappa1 = [10, 10, 2.8] 1/s inside the sigma patch = PX4 MC_ROLL_P, MC_PITCH_P (as config/gains_pid.yaml: 10) and MC_YAW_P 2.8 [PX4]; change with alpha or sigma [PROPOSED]
    rate_max: [8.0, 8.0, 3.490658503988659]  # [rad/s] body-rate command limit: config/gains_pid.yaml rate_max_rp 8 (tuned), MC_YAWRATE_MAX 200 deg/s [PX4]
  schedule:                      # gains scheduled from the vehicle and the rate (core/schedule.py, docs/scheduling.md)
    enabled: 1                   # [-] 1: scale the bandwidth gains by r_a, 0: use them as written
    phase_margin_deg: 25.0       # [deg] of the linearised roll/pitch loop over the mean rotor time constant + 1.5 periods; the reference keeps r_a = 1 (26-36 deg at 250-1000 Hz)
