"""quad_fntsmc: FNTSMC + RBFNN quadrotor flight control for ROS 2.

The pure algorithm code is in :mod:`quad_fntsmc.core` (no ROS imports); the rclpy nodes are in
:mod:`quad_fntsmc.nodes`.
"""

__version__ = '0.1.0'
