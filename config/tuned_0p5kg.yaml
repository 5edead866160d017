# Gains tuned by `quad-fntsmc tune` for controller fntsmc_rbfnn.
# ROS 2 params file: --ros-args --params-file THIS (position_controller and attitude_controller sections);
# core: make_controller(name, vehicle, gains=quad_fntsmc.evaluation.tune.load_tuned(THIS)).
# scenarios: figure8_wind,helix_disturbed,step
# vehicle: 0.5 kg, inertia [0.00365, 0.00368, 0.00703], T/W 3.50 (config/vehicle_0p5kg.yaml)
# samples per scenario: 4, seed 0, mass +-10%, inertia +-10%, wind scenario, duration scenario
# budget 160: 150 evaluations in 77 s
# cost (mean over scenarios of p95 RMSE + 0.02 x chattering, + 10 x failure fraction) [m]:
#   start 0.0163584, tuned 0.00890351
#   p95 RMSE per scenario [m]: start [0.01868, 0.00756, 0.00229], tuned [0.01126, 0.00549, 0.00134]
#   failures: start 0/12, tuned 0/12
# tuned parameters (start -> tuned):
#   position.fntsmc.beta[0,1,2]: 1.5 -> 2.57385
#   position.fntsmc.k1[0,1,2]: 2 -> 0.421628
#   position.fntsmc.k2[0,1,2]: 1 -> 0.571133
#   position.fntsmc.alpha[0,1,2]: 0.714286 -> 0.74722
#   position.fntsmc.sigma[0,1,2]: 0.05 -> 0.0194108
#   position.rbfnn.gamma[0,1,2]: 20 -> 11.2938
#   attitude.fntsmc.beta[0,1]: 8 -> 18.0525
#   attitude.fntsmc.k1[0,1]: 15 -> 4.39755
#   attitude.fntsmc.k2[0,1]: 5 -> 5.74621
#   attitude.fntsmc.alpha[0,1]: 0.714286 -> 0.572236
#   attitude.fntsmc.sigma[0,1]: 0.02 -> 0.0869953
#   attitude.rbfnn.gamma[0,1]: 200 -> 342.216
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
    fntsmc.alpha: [0.7472196193141653, 0.7472196193141653, 0.7472196193141653]
    fntsmc.beta: [2.5738459670689116, 2.5738459670689116, 2.5738459670689116]
    fntsmc.sigma: [0.019410799437791813, 0.019410799437791813, 0.019410799437791813]
    fntsmc.k1: [0.4216283516833967, 0.4216283516833967, 0.4216283516833967]
    fntsmc.k2: [0.5711330104096456, 0.5711330104096456, 0.5711330104096456]
    fntsmc.rho: [0.5, 0.5, 0.5]
    fntsmc.k_s: [0.0, 0.0, 0.0]
    fntsmc.eps_b: [0.05, 0.05, 0.05]
    rbfnn.enabled: 1
    rbfnn.nodes: 5
    rbfnn.width: 1.0
    rbfnn.scale_e: [1.0, 1.0, 1.0]
    rbfnn.scale_edot: [1.0, 1.0, 1.0]
    rbfnn.gamma: [11.293818019640705, 11.293818019640705, 11.293818019640705]
    rbfnn.sigma_w: [0.05, 0.05, 0.05]
    rbfnn.w_max: [30.0, 30.0, 30.0]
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
    fntsmc.alpha: [0.5722360448284485, 0.5722360448284485, 0.7142857142857143]
    fntsmc.beta: [18.052479056066613, 18.052479056066613, 8.0]
    fntsmc.sigma: [0.08699534123583912, 0.08699534123583912, 0.02]
    fntsmc.k1: [4.3975485521865005, 4.3975485521865005, 15.0]
    fntsmc.k2: [5.746208762727809, 5.746208762727809, 5.0]
    fntsmc.rho: [0.5, 0.5, 0.5]
    fntsmc.k_s: [0.0, 0.0, 0.0]
    fntsmc.eps_b: [0.05, 0.05, 0.05]
    rbfnn.enabled: 1
    rbfnn.nodes: 5
    rbfnn.width: 1.0
    rbfnn.scale_e: [0.3, 0.3, 0.3]
    rbfnn.scale_edot: [1.0, 1.0, 1.0]
    rbfnn.gamma: [342.21555748735005, 342.21555748735005, 200.0]
    rbfnn.sigma_w: [0.05, 0.05, 0.05]
    rbfnn.w_max: [300.0, 300.0, 300.0]
    command_filter.omega_n: 40.0
    command_filter.zeta: 0.9
    command_filter.ff_scale: 0.25
    limits.torque: [1.0, 1.0, 1.0]
