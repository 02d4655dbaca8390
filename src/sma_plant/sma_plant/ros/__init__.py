"""Shared ROS 2 node plumbing for every package's nodes (not physics): parameters with
descriptors and ranges, QoS, diagnostics, tick synchronisation, deadline ticker, spin
and executors, the LoopNode base (``node_util``), and the in-process test harness
(``testing``).

It lives in sma_plant because every package already depends on sma_plant. ROS code:
imports rclpy; the science modules never import it.
"""
