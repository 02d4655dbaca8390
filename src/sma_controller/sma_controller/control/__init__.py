"""The control laws: zones, the PIDs (fixed, variable, switched) and the references.

Science: imports no rclpy and nothing from ``sma_controller.nodes``, ``.experiments`` or
``.graph``; may import ``sma_plant.model`` and ``sma_ekf.filter``. The nodes and the
offline experiments call these laws; they never call back.
"""
