"""``python -m sma_controller.bringup``: the documented command, kept at its path.

The code lives in :mod:`sma_controller.graph.bringup`; import it from there (test_layout
checks that nothing imports this module).
"""

from sma_controller.graph.bringup.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
