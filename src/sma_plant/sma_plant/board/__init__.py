"""The board side of the hardware swap: the serial protocol (``protocol``, PROTOCOL.md),
the board emulator on a pseudo-terminal (``emulator``) and the serial driver node
(``driver_node``, same topics as the simulated plant).

``protocol`` and ``emulator`` import no rclpy (the emulator runs the model); only
``driver_node`` is ROS code (it uses ``sma_plant.ros``).
"""
