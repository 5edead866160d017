"""The MAVLink edge: the bridge to real autopilots (PX4, ArduPilot) over pymavlink.

- ``frames`` - every ENU/NED and FLU/FRD conversion (pure numpy/float math, no pymavlink);
- ``link`` - a thread-safe MAVLink link (heartbeats, commands, parameters, signing, counters).

Nothing here imports rclpy or ROS message packages: the ROS node wraps these modules. The package
imports neither submodule itself, so using ``frames`` does not load pymavlink.
"""
