"""The simulated plant node (``plant_node``): sma_plant.model's Actuator on the graph.

Thin ROS code: may import rclpy, ``sma_msgs``, ``sma_plant.ros`` and ``sma_plant.model``.
"""
