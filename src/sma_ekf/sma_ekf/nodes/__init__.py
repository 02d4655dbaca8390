"""The estimator node (``ekf_node``): sma_ekf.filter's StateEstimator on the graph.

Thin ROS code: may import rclpy, ``sma_msgs``, ``sma_plant.ros`` and the science modules.
"""
