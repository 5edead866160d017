"""Index layout of the flat float64 arrays that the compiled kernels exchange.

Every kernel in :mod:`quad_fntsmc.core` works on flat ``float64`` arrays so that the same code runs
for one vehicle (1-D arrays) and for a batch (one row per vehicle). Frames: world ENU, body FLU,
quaternion ``(x, y, z, w)`` rotating body vectors into the world frame; SI units throughout.

Plant state ``x`` (``STATE_SIZE``)
    ``P`` position [m] world ENU, ``V`` velocity [m/s] world ENU, ``Q`` quaternion (x, y, z, w)
    body->world, ``W`` angular velocity [rad/s] body FLU, ``ROTOR`` rotor speeds [rad/s] (>= 0).

Measurement ``meas`` (``MEAS_SIZE``) - what a controller sees
    the first 13 entries of the state (``P, V, Q, W``, possibly noisy) and ``ADAPT``: 1.0 when the
    vehicle is armed and airborne (online adaptation allowed), 0.0 to freeze every estimator.

Reference ``ref`` (``REF_SIZE``) - a trajectory sample
    ``RP`` position [m], ``RV`` velocity [m/s], ``RA`` acceleration [m/s^2], ``RJ`` jerk [m/s^3],
    ``RS`` snap [m/s^4] (world ENU); ``RYAW`` yaw [rad] (ENU, from +x towards +y),
    ``RYAW_RATE`` [rad/s], ``RYAW_ACC`` [rad/s^2].

Attitude setpoint ``attsp`` (``ATTSP_SIZE``) - position loop -> attitude loop
    ``SP_THRUST`` collective thrust [N] along body +z, ``SP_Q`` desired attitude quaternion
    (x, y, z, w) body->world, ``SP_W`` desired body rate [rad/s] FLU (feed-forward, 0 if unknown),
    ``SP_WDOT`` desired body angular acceleration [rad/s^2] FLU (feed-forward, 0 if unknown),
    ``SP_VALID`` 1.0 when the setpoint is executable.

Position-loop info ``pinfo`` (``PINFO_SIZE``)
    ``PI_UP`` the virtual control u_p [m/s^2] (commanded acceleration, gravity excluded),
    ``PI_FHAT`` the network's estimate of the lumped position disturbance [m/s^2],
    ``PI_SAT`` 1.0 when u_p was clamped (tilt or thrust limit), ``PI_S`` sliding variable (3,),
    ``PI_WNORM`` norm of the position networks' weights.

Controller output ``out`` (``OUT_SIZE``)
    ``O_THRUST`` collective thrust [N] along body +z, ``O_TORQUE`` torque [N m] body FLU,
    ``O_VALID`` 1.0 when the command is executable (never NaN when valid), ``O_SAT`` 1.0 when the
    command was clipped to the vehicle's limits, ``O_ATT_D`` desired roll, pitch, yaw [rad]
    (ZYX Euler, ENU/FLU), ``O_FHAT`` attitude-channel disturbance estimate [rad/s^2],
    ``O_S`` attitude sliding variable (3,), ``O_WNORM`` norm of the attitude networks' weights.

Rates output ``rout`` (``RATES_OUT_SIZE``) - attitude half -> an autopilot's rate loop
    ``R_THRUST`` collective thrust [N] along body +z, ``R_RATE`` body-rate command [rad/s] FLU,
    ``R_VALID`` 1.0 when the command is executable, ``R_SAT`` 1.0 when the thrust or a rate was
    clipped to its limit.
"""

# plant state
P = slice(0, 3)
V = slice(3, 6)
Q = slice(6, 10)
W = slice(10, 13)
ROTOR = slice(13, 17)
STATE_SIZE = 17

# measurement
ADAPT = 13
MEAS_SIZE = 14

# reference
RP = slice(0, 3)
RV = slice(3, 6)
RA = slice(6, 9)
RJ = slice(9, 12)
RS = slice(12, 15)
RYAW = 15
RYAW_RATE = 16
RYAW_ACC = 17
REF_SIZE = 18

# attitude setpoint
SP_THRUST = 0
SP_Q = slice(1, 5)
SP_W = slice(5, 8)
SP_WDOT = slice(8, 11)
SP_VALID = 11
ATTSP_SIZE = 12

# position-loop info
PI_UP = slice(0, 3)
PI_FHAT = slice(3, 6)
PI_SAT = 6
PI_S = slice(7, 10)
PI_WNORM = 10
PINFO_SIZE = 11

# controller output
O_THRUST = 0
O_TORQUE = slice(1, 4)
O_VALID = 4
O_SAT = 5
O_ATT_D = slice(6, 9)
O_FHAT = slice(9, 12)
O_S = slice(12, 15)
O_WNORM = 15
OUT_SIZE = 16

# rates output
R_THRUST = 0
R_RATE = slice(1, 4)
R_VALID = 4
R_SAT = 5
RATES_OUT_SIZE = 6
