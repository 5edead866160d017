# ROS 2 parameters of the quad_fntsmc node graph (docs/interfaces.md lists every parameter).
# Use: --ros-args --params-file config/quad_fntsmc.yaml -r __ns:=/uav1
# Gains below are the controller 'fntsmc_rbfnn' defaults and must equal config/gains_fntsmc.yaml
# (test/nodes/test_params.py checks it). For controller pid / se3 replace the gain sections with
# that controller's groups (names <group>.<gain>); unknown entries are reported at start-up.
# Parameters that a `scenario` provides (vehicle.*, rates, trajectory, noise, disturbance, initial
# state, seed, duration) are deliberately NOT listed: a value here would override the scenario.
/**:
  ros__parameters:
    lockstep: false            # true: nodes step on messages (plant drives /clock), see interfaces.md
    scenario: ''               # e.g. helix_disturbed; '' = explicit parameters / built-in defaults
    use_sim_time: false        # true for every node except the plant in lockstep / sim-clock runs

/**/trajectory:
  ros__parameters:
    # rate_hz [Hz]: the reference rate; keep it the position loop's (both default to the
    # scenario's position_rate_hz, 100 Hz without a scenario). Lockstep: one sample per period.
    lockstep_lookahead_steps: 4  # lockstep: references published up to this many /clock ticks ahead
    # kind (hover | step | circle | helix | figure8 | waypoints) and its <kind>.<name> parameters
    # come from the scenario (default kind: hover at [0, 0, 1] m); set them here to override.
    goal.max_speed: 1.0        # [m/s] peak speed of goal_pose / parameter-change transfers
    goal.max_yaw_rate: 1.0     # [rad/s]
    path.speed: 1.0            # [m/s] mean speed along a `waypoints` path

/**/position_controller:
  ros__parameters:
    # controller (fntsmc_rbfnn | fntsmc | pid | se3, default fntsmc_rbfnn) is left to the command
    # line: a node-specific entry here would beat a wildcard `-p controller:=pid` (rcl precedence).
    gains_for: fntsmc_rbfnn    # the gains below are ignored (core defaults) for another controller
    adapt: true                # online RBFNN adaptation
    odom_timeout_s: 0.5        # [s] -> BLIND_HOLD
    reference_timeout_s: 0.5   # [s] -> HOLD
    hold_time_s: 2.0           # [s] BLIND_HOLD before BLIND_LAND
    land_thrust_factor: 0.9    # [-] of nominal hover thrust in BLIND_LAND
    clock_stall_s: 1.0         # [s] wall time without /clock progress -> inputs stale
    predict_lag_s: 0.0         # [s] prediction over the odometry's age + this dead time (0: off; over an autopilot the graph sets 0.02)
    predict_max_s: 0.3         # [s] the prediction reaches at most this far past the odometry stamp
    fntsmc.alpha: [0.7142857142857143, 0.7142857142857143, 0.7142857142857143]  # terminal exponent alpha of seed eq. 
    fntsmc.beta: [1.5, 1.5, 1.5]  # manifold gain beta, eq. (8), per axis [x, y, z] [m^(1-alpha)/s] (0, 1e+06]
    fntsmc.sigma: [0.05, 0.05, 0.05]  # half-width of the C1 patch, eq. (9) [m] (0, 10]
    fntsmc.k1: [2.0, 2.0, 2.0]  # linear reaching gain k1, alg. 3.2 [1/s] (0, 1e+06]
    fntsmc.k2: [1.0, 1.0, 1.0]  # power reaching gain k2, alg. 3.2 [m/s^2^(1-rho)] (0, 1e+06]
    fntsmc.rho: [0.8, 0.8, 0.8]  # reaching exponent rho, alg. 3.2 [-] (0, 1)
    fntsmc.k_s: [0.0, 0.0, 0.0]  # robust tanh term gain, (C1)/(C2) [m/s^2] [0, 1e+06]
    fntsmc.eps_b: [0.05, 0.05, 0.05]  # boundary layer of the tanh term [m/s] (0, 1e+06]
    rbfnn.enabled: 1  # use the RBFNN estimate (1) or not (0, controller "fntsmc") [0, 1]
    rbfnn.nodes: 5  # Gaussian nodes per channel [-] [3, 25]
    rbfnn.width: 1.0  # node width b in normalised input units [-] (0, 10]
    rbfnn.scale_e: [1.0, 1.0, 1.0]  # input scale c1 of the error [m] (0, 1e+06]
    rbfnn.scale_edot: [1.0, 1.0, 1.0]  # input scale c2 of the error rate [m/s] (0, 1e+06]
    rbfnn.gamma: [20.0, 20.0, 20.0]  # learning rate Gamma [m/s^2 per (m/s) per s] (0, 1e+06]
    rbfnn.sigma_w: [0.05, 0.05, 0.05]  # sigma-modification leakage [1/s] [0, 1e+06]
    rbfnn.w_max: [30.0, 30.0, 30.0]  # weight norm bound (projection) [m/s^2] (0, 1e+06]
    rbfnn.s_norm: [0.5, 0.5, 0.5]  # adaptation normalisation: learn from s/(1+(s/s_norm)^2) [m/s] (0, 1e+06]
    rate_feedforward.enabled: 1  # SP_W = body rate of the commanded attitude (1) or zeros (0) [0, 1]
    rate_feedforward.tau: 0.03  # low-pass time constant of that body rate [s] (0, 1]
    limits.tilt_max: 0.6108652381980153  # maximum tilt of the thrust vector from vertical [rad] (0, 1.4]
    limits.thrust_min: 0.15  # minimum collective thrust, fraction of the nominal maximum thrust [-] [0, 1)
    limits.thrust_max: 0.9  # maximum collective thrust, fraction of the nominal maximum thrust [-] (0, 1]
    schedule.enabled: 1  # scale the bandwidth gains with the inner loop (1) or use them as written (0); docs/scheduling.md [0, 1]
    schedule.inner_lag_s: 0.0  # inner-loop lag [s]; 0 = our attitude loop on this vehicle, else declared (an autopilot's) [0, 5]

/**/attitude_controller:
  ros__parameters:
    gains_for: fntsmc_rbfnn
    trigger: odom              # real time: loop on each odometry (at most rate_hz; the timer covers lost odometry) | timer
    adapt: true
    odom_timeout_s: 0.5        # [s] -> BLIND_DESCENT
    setpoint_timeout_s: 0.5    # [s] -> LEVEL_DESCENT
    land_thrust_factor: 0.9    # [-] of nominal hover thrust while descending
    clock_stall_s: 1.0
    fntsmc.alpha: [0.7142857142857143, 0.7142857142857143, 0.7142857142857143]  # terminal exponent alpha of seed eq. 
    fntsmc.beta: [8.0, 8.0, 8.0]  # manifold gain beta, eq. (8), per axis [roll, pitch, yaw] [rad^(1-alpha)/s] (0, 1e+
    fntsmc.sigma: [0.02, 0.02, 0.02]  # half-width of the C1 patch, eq. (9) [rad] (0, 10]
    fntsmc.k1: [15.0, 15.0, 15.0]  # linear reaching gain k1, alg. 3.2 [1/s] (0, 1e+06]
    fntsmc.k2: [5.0, 5.0, 5.0]  # power reaching gain k2, alg. 3.2 [rad/s^2^(1-rho)] (0, 1e+06]
    fntsmc.rho: [0.8, 0.8, 0.8]  # reaching exponent rho, alg. 3.2 [-] (0, 1)
    fntsmc.k_s: [0.0, 0.0, 0.0]  # robust tanh term gain, (C1)/(C2) [rad/s^2] [0, 1e+06]
    fntsmc.eps_b: [0.05, 0.05, 0.05]  # boundary layer of the tanh term [rad/s] (0, 1e+06]
    rbfnn.enabled: 1  # use the RBFNN estimate (1) or not (0, controller "fntsmc") [0, 1]
    rbfnn.nodes: 5  # Gaussian nodes per channel [-] [3, 25]
    rbfnn.width: 1.0  # node width b in normalised input units [-] (0, 10]
    rbfnn.scale_e: [0.3, 0.3, 0.3]  # input scale c1 of the error [rad] (0, 1e+06]
    rbfnn.scale_edot: [1.0, 1.0, 1.0]  # input scale c2 of the error rate [rad/s] (0, 1e+06]
    rbfnn.gamma: [200.0, 200.0, 200.0]  # learning rate Gamma [rad/s^2 per (rad/s) per s] (0, 1e+06]
    rbfnn.sigma_w: [0.05, 0.05, 0.05]  # sigma-modification leakage [1/s] [0, 1e+06]
    rbfnn.w_max: [300.0, 300.0, 300.0]  # weight norm bound (projection) [rad/s^2] (0, 1e+06]
    rbfnn.s_norm: [0.5, 0.5, 0.5]  # adaptation normalisation: learn from s/(1+(s/s_norm)^2) [rad/s] (0, 1e+06]
    command_filter.omega_n: 40.0  # natural frequency of the Theta_d filter [rad/s] (0, 1000]
    command_filter.zeta: 0.9  # damping ratio of the Theta_d filter [-] (0, 5]
    command_filter.ff_scale: 0.25  # scale of the Theta_d_ddot feed-forward (P5) [-] [0, 1]
    limits.torque: [1.0, 1.0, 1.0]  # torque limit per axis [roll, pitch, yaw], fraction of the nominal vehicle torque
    rate_output.beta: [2.5435221812956046, 2.5435221812956046, 0.7121862107627692]  # rates output beta_r
    rate_output.rate_max: [8.0, 8.0, 3.490658503988659]  # body-rate command limit [rad/s] (0, 50]
    schedule.enabled: 1  # scale the bandwidth gains from the vehicle and the rate (1) or use them as written (0); docs/scheduling.md [0, 1]
    schedule.phase_margin_deg: 25.0  # phase margin of the linearised roll/pitch loop over the mean rotor time constant + 1.5 periods [deg] (0, 89]

/**/plant:
  ros__parameters:
    lockstep_resend_s: 0.5     # [s] wall: re-publish a step nobody answered
    clock_rate_hz: 100.0       # [Hz of sim time] /clock rate (0 = every step; gazebo_ros publishes 10 Hz by default)
    lockstep_wait_subscribers: 0  # lockstep: hold step 0 until ground_truth/odom has this many subscribers (the launcher sets 1 for its monitor)
    # Not listed (command line / launcher): backend (sim; mavlink refused until the MAVLink
    # issue), publish_clock (true: exactly one plant per graph owns /clock), duration_s (0 = run
    # forever, else from the scenario), exit_on_finish (false), control/physics rates, seed,
    # vehicle.*, noise.*, disturbance.*, initial.* (from the scenario or built-in defaults).
