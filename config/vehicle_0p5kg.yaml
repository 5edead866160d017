# A 0.5 kg quadrotor (inertia from the issue: diag(3.65e-3, 3.68e-3, 7.03e-3) kg m^2).
# VehicleParams fields (quad_fntsmc/core/vehicle.py); load with
# quad_fntsmc.evaluation.tune.load_vehicle or `--vehicle config/vehicle_0p5kg.yaml`.
# Rotors: the Iris rotors (k_f 5.84e-6, 1100 rad/s) would give T/W 5.8 and 2.5 N m of roll
# torque (685 rad/s^2) on this frame, so k_f is scaled for T/W = 3.5 and the arm shortened to a
# 330 mm-class frame; drag scaled with frontal area ((1/3)^(2/3)), smaller rotor inertia.
mass: 0.5
inertia: [3.65e-3, 3.68e-3, 7.03e-3]
arm_length: 0.165
k_f: 3.547e-6          # 4 k_f omega_max^2 = 17.17 N = 3.5 x 0.5 kg x g
omega_max: 1100.0
rotor_inertia: 1.0e-5
drag_force: [0.12, 0.12, 0.145]
drag_torque: [0.005, 0.005, 0.007]
