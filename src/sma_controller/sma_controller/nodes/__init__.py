"""The ROS 2 nodes of sma_controller (reference, zone selector, controller, open loop)
and their input plumbing (``inputs``: the tick's last inputs, the duplicate-tick
re-publish).

Thin: a node maps topics and parameters onto the laws of ``sma_controller.control`` (or
the open-loop generators of ``.experiments.loop``). May import rclpy, ``sma_msgs``,
``sma_plant.ros`` (the shared node plumbing) and the science modules; never
``sma_controller.graph``.
"""
