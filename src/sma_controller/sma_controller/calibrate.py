"""``python -m sma_controller.calibrate``: the documented command, kept at its path.

The code lives in :mod:`sma_controller.graph.calibrate`; import it from there (test_layout
checks that nothing imports this module).
"""

from sma_controller.graph.calibrate import main

if __name__ == "__main__":
    raise SystemExit(main())
