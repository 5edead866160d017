"""Thin rclpy nodes around :mod:`quad_fntsmc.core` (topics and parameters: docs/interfaces.md).

``trajectory_node``, ``position_controller_node``, ``attitude_controller_node`` and ``plant_node``
only convert messages, call the core and publish. Shared plumbing: ``conversions`` (msg <-> core
value objects), ``params`` (descriptors, gain parameters), ``qos``, ``failsafe`` (watchdogs,
named states), ``diagnostics``.
"""
