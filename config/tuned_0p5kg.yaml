# Gains tuned by `quad-fntsmc tune` for controller fntsmc_rbfnn.
# ROS 2 params file: --ros-args --params-file THIS (position_controller and attitude_controller sections);
# core: make_controller(name, vehicle, gains=quad_fntsmc.evaluation.tune.load_tuned(THIS)).
# scenarios: figure8_wind,helix_disturbed,step
# vehicle: 0.5 kg, inertia [0.00365, 0.00368, 0.00703], T/W 3.50 (config/vehicle_0p5kg.yaml)
# samples per scenario: 4, seed 0, mass +-10%, inertia +-10%, wind scenario, duration scenario
# budget 160: 150 evaluations in 12 s
# cost (mean over scenarios of p95 RMSE + 0.02 x chattering, + 10 x failure fraction) [m]:
#   start 0.0107322, tuned 0.00364567
#   p95 RMSE per scenario [m]: start [0.02005, 0.00834, 0.00222], tuned [0.00552, 0.00299, 0.00069]
#   failures: start 0/12, tuned 0/12
# tuned parameters (start -> tuned):
#   position.fntsmc.beta[0,1,2]: 1.5 -> 4.79503
#   position.fntsmc.k1[0,1,2]: 2 -> 1.60915
#   position.fntsmc.k2[0,1,2]: 1 -> 0.633695
#   position.fntsmc.alpha[0,1,2]: 0.714286 -> 0.70584
#   position.fntsmc.sigma[0,1,2]: 0.05 -> 0.028602
#   position.rbfnn.gamma[0,1,2]: 20 -> 8.9372
#   attitude.fntsmc.beta[0,1]: 8 -> 39.9488
#   attitude.fntsmc.k1[0,1]: 15 -> 12.4375
#   attitude.fntsmc.k2[0,1]: 5 -> 3.73685
#   attitude.fntsmc.alpha[0,1]: 0.714286 -> 0.730151
#   attitude.fntsmc.sigma[0,1]: 0.02 -> 0.0325672
#   attitude.rbfnn.gamma[0,1]: 200 -> 240.48
/**/position_controller:
  ros__parameters:
    controller: fntsmc_rbfnn
    vehicle.mass: 0.5
    vehicle.inertia: [0.00365, 0.00368, 0.00703]
    vehicle.arm_length: 0.165
    vehicle.k_f: 3.547e-06
    vehicle.c_m: 0.06
    vehicle.omega_max: 1100.0
    vehicle.omega_min: 0.0
    vehicle.tau_up: 0.0125
    vehicle.tau_down: 0.025
    vehicle.rotor_inertia: 1.0e-05
    vehicle.drag_force: [0.12, 0.12, 0.145]
    vehicle.drag_torque: [0.005, 0.005, 0.007]
    vehicle.gravity: 9.80665
    fntsmc.alpha: [0.7058399406529265, 0.7058399406529265, 0.7058399406529265]
    fntsmc.beta: [4.795034172361878, 4.795034172361878, 4.795034172361878]
    fntsmc.sigma: [0.028602022024415027, 0.028602022024415027, 0.028602022024415027]
    fntsmc.k1: [1.609148980351111, 1.609148980351111, 1.609148980351111]
    fntsmc.k2: [0.6336948851190378, 0.6336948851190378, 0.6336948851190378]
    fntsmc.rho: [0.8, 0.8, 0.8]
    fntsmc.k_s: [0.0, 0.0, 0.0]
    fntsmc.eps_b: [0.05, 0.05, 0.05]
    rbfnn.enabled: 1
    rbfnn.nodes: 5
    rbfnn.width: 1.0
    rbfnn.scale_e: [1.0, 1.0, 1.0]
    rbfnn.scale_edot: [1.0, 1.0, 1.0]
    rbfnn.gamma: [8.937198556975353, 8.937198556975353, 8.937198556975353]
    rbfnn.sigma_w: [0.05, 0.05, 0.05]
    rbfnn.w_max: [30.0, 30.0, 30.0]
    rbfnn.s_norm: [0.5, 0.5, 0.5]
    limits.tilt_max: 0.6108652381980153
    limits.thrust_min: 0.15
    limits.thrust_max: 0.9
/**/attitude_controller:
  ros__parameters:
    controller: fntsmc_rbfnn
    vehicle.mass: 0.5
    vehicle.inertia: [0.00365, 0.00368, 0.00703]
    vehicle.arm_length: 0.165
    vehicle.k_f: 3.547e-06
    vehicle.c_m: 0.06
    vehicle.omega_max: 1100.0
    vehicle.omega_min: 0.0
    vehicle.tau_up: 0.0125
    vehicle.tau_down: 0.025
    vehicle.rotor_inertia: 1.0e-05
    vehicle.drag_force: [0.12, 0.12, 0.145]
    vehicle.drag_torque: [0.005, 0.005, 0.007]
    vehicle.gravity: 9.80665
    fntsmc.alpha: [0.7301506277261134, 0.7301506277261134, 0.7142857142857143]
    fntsmc.beta: [39.94876484884785, 39.94876484884785, 8.0]
    fntsmc.sigma: [0.032567218673041604, 0.032567218673041604, 0.02]
    fntsmc.k1: [12.43746610085658, 12.43746610085658, 15.0]
    fntsmc.k2: [3.736850674123199, 3.736850674123199, 5.0]
    fntsmc.rho: [0.8, 0.8, 0.8]
    fntsmc.k_s: [0.0, 0.0, 0.0]
    fntsmc.eps_b: [0.05, 0.05, 0.05]
    rbfnn.enabled: 1
    rbfnn.nodes: 5
    rbfnn.width: 1.0
    rbfnn.scale_e: [0.3, 0.3, 0.3]
    rbfnn.scale_edot: [1.0, 1.0, 1.0]
    rbfnn.gamma: [240.4799792735391, 240.4799792735391, 200.0]
    rbfnn.sigma_w: [0.05, 0.05, 0.05]
    rbfnn.w_max: [300.0, 300.0, 300.0]
    rbfnn.s_norm: [0.5, 0.5, 0.5]
    command_filter.omega_n: 40.0
    command_filter.zeta: 0.9
    command_filter.ff_scale: 0.25
    limits.torque: [1.0, 1.0, 1.0]
