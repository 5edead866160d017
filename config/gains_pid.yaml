# Default gains of the PX4-style cascaded PID baseline (quad_fntsmc/core/pid.py).
# The ONLY place these defaults live. Structure: {half: {group: {gain: value}}}.
# Gains are per unit mass / inertia (m/s^2, rad/s^2), so one set flies any vehicle from its nominal
# VehicleParams (the controller multiplies by nominal mass / inertia).
# Tags: [PX4] = PX4 default parameter (PX4-Autopilot main, *_params.yaml / parameter reference),
#       [PX4->SI] = PX4 normalised value converted (see below), [tuned] = changed after closed-loop
#       runs on the default 1.5 kg vehicle (quad_fntsmc.core.sim scenarios), reason given.
#
# Rate-loop conversion [PX4->SI]: PX4's rate PID outputs a normalised torque u in [-1, 1]; we take
# u = 1 as the vehicle's full per-axis torque (two rotors at max, two at zero), so
#   k [rad/s^2 per rad/s] = k_PX4 * tau_max / I.
# Default 1.5 kg vehicle (Iris values, vehicle.py): f_max = 5.84e-6 * 1100^2 = 7.066 N per rotor,
#   roll/pitch: tau_max = 2 * (0.25/sqrt 2) * 7.066 = 2.498 N m, I = 0.029125 -> 85.8 rad/s^2
#   yaw:        tau_max = 2 * 0.06 * 7.066 = 0.848 N m,         I = 0.055225 -> 15.35 rad/s^2
position:
  position:
    kp_xy: 3.0           # [1/s] PX4 MPC_XY_P 0.95 -> 3.0 [tuned]: PX4 defaults gave 0.13-0.47 m RMSE
                         # (circle, helix_disturbed); a 2-D sweep kp x kv x ki picked 3 / 10 / 20
    kp_z: 3.0            # [1/s] PX4 MPC_Z_P 1.0 -> 3.0 [tuned] (same sweep, z = xy)
  velocity:
    kp_xy: 10.0          # [1/s] PX4 MPC_XY_VEL_P_ACC 1.8 -> 10 [tuned]
    kp_z: 10.0           # [1/s] PX4 MPC_Z_VEL_P_ACC 4.0 -> 10 [tuned]
    ki_xy: 20.0          # [1/s^2] PX4 MPC_XY_VEL_I_ACC 0.4 -> 20 [tuned]: the 0.8 rad/s force
                         # disturbance of helix_disturbed needs integral action well above 0.8 rad/s
    ki_z: 20.0           # [1/s^2] PX4 MPC_Z_VEL_I_ACC 2.0 -> 20 [tuned]
    kd_xy: 0.2           # [-] MPC_XY_VEL_D_ACC [PX4]
    kd_z: 0.0            # [-] MPC_Z_VEL_D_ACC [PX4]
    int_max_xy: 9.80665  # [m/s^2] PX4 bounds only z explicitly (by g); xy the same bound here
    int_max_z: 9.80665   # [m/s^2] PX4 _velocityControl: |i_z| <= g
    d_cutoff_hz: 5.0     # [Hz] MPC_VELD_LP [PX4]
  limits:
    vel_max_xy: 12.0     # [m/s] MPC_XY_VEL_MAX [PX4]
    vel_max_up: 3.0      # [m/s] MPC_Z_VEL_MAX_UP [PX4]
    vel_max_down: 1.5    # [m/s] MPC_Z_VEL_MAX_DN [PX4]
    tilt_max_deg: 45.0   # [deg] MPC_TILTMAX_AIR [PX4]
    thrust_min: 0.12     # [-] MPC_THR_MIN [PX4]
    thrust_max: 0.9      # [-] PX4 MPC_THR_MAX is 1.0; 0.9 keeps torque headroom in our mixer
  schedule:                      # gains scheduled from the vehicle (core/schedule.py, docs/scheduling.md)
    enabled: 1                   # [-] 1: scale the bandwidth gains by r_p, 0: use them as written
    inner_lag_s: 0.0             # [s] inner-loop lag; 0 = our attitude loop on this vehicle (r_p = r_a), else declared (an autopilot's): r_p = min(1, 0.045 / inner_lag_s)
attitude:
  attitude:
    kp_roll: 10.0        # [1/s] PX4 MC_ROLL_P 6.5 -> 10 [tuned]: keeps the attitude loop >= 3x
                         # faster than the (faster) velocity loop
    kp_pitch: 10.0       # [1/s] PX4 MC_PITCH_P 6.5 -> 10 [tuned]
    kp_yaw: 2.8          # [1/s] MC_YAW_P [PX4]
    yaw_weight: 0.4      # [-] MC_YAW_WEIGHT [PX4]
    rate_max_rp: 8.0     # [rad/s] PX4 MC_ROLLRATE_MAX 220 deg/s = 3.84 -> 8 (458 deg/s) [tuned]: with
                         # 3.84 a raw 1 m step overshot 43 % (reversing a 45 deg tilt took 0.4 s); 0 % now
    rate_max_yaw: 3.490658503988659  # [rad/s] MC_YAWRATE_MAX 200 deg/s [PX4]
  rate:
    kp_rp: 35.0          # [1/s] MC_ROLLRATE_P 0.15 * 85.8 = 12.87 [PX4->SI] -> 35 [tuned]: rate-loop
                         # bandwidth ~35 rad/s, below the 1/(2 tau_up) = 40 rad/s rotor limit
    ki_rp: 46.7          # [1/s^2] MC_ROLLRATE_I 0.2 * 85.8 = 17.16 [PX4->SI] -> 46.7 [tuned]
                         # (PX4's I/P ratio 1.33 kept; 3 rad/s^2 torque disturbance of helix_disturbed)
    kd_rp: 0.3           # [-] MC_ROLLRATE_D 0.003 * 85.8 = 0.257 [PX4->SI] -> 0.3 [tuned]
    ff_rp: 0.0           # [1/s] MC_ROLLRATE_FF 0 [PX4]
    int_lim_rp: 25.73    # [rad/s^2] MC_RR_INT_LIM 0.3 * 85.8 [PX4->SI]
    kp_yaw: 10.0         # [1/s] MC_YAWRATE_P 0.2 * 15.35 = 3.07 [PX4->SI] -> 10 [tuned]: with 3.07 the
                         # 1 rad/s^2 yaw disturbance left 0.08 rad attitude RMSE (0.02 now)
    ki_yaw: 10.0         # [1/s^2] MC_YAWRATE_I 0.1 * 15.35 = 1.54 [PX4->SI] -> 10 [tuned]
    kd_yaw: 0.0          # [-] MC_YAWRATE_D 0 [PX4]
    ff_yaw: 0.0          # [1/s] MC_YAWRATE_FF 0 [PX4]
    int_lim_yaw: 10.0    # [rad/s^2] MC_YR_INT_LIM 0.3 * 15.35 = 4.61 [PX4->SI] -> 10 [tuned]
    d_cutoff_hz: 30.0    # [Hz] IMU_DGYRO_CUTOFF [PX4]
    gyro_comp: 0         # [-] PX4 has no w x Jw term
    torque_limit: 1.0    # [-] of VehicleParams.torque_max(); the mixer does the rest
  schedule:                      # gains scheduled from the vehicle and the rate (core/schedule.py, docs/scheduling.md)
    enabled: 1                   # [-] 1: scale the bandwidth gains by r_a, 0: use them as written
    phase_margin_deg: 25.0       # [deg] of the linearised roll/pitch loop over the mean rotor time constant + 1.5 periods; the reference keeps r_a = 1 (26-36 deg at 250-1000 Hz)
