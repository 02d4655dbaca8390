"""The offline experiments: the closed loop without ROS (``loop``), the protocols of
MODEL.md section 10 (``protocols_*``) and their runner (``runner``, typed as
``python -m sma_controller.experiment``).

Science: imports no rclpy and nothing from ``sma_controller.nodes`` or ``.graph``; may
import ``sma_controller.control``, ``sma_plant.model`` and ``sma_ekf.filter``.
"""
