"""``python -m sma_controller.experiment``: the documented command, kept at its path.

The code lives in :mod:`sma_controller.experiments.runner`; import it from there
(test_layout checks that nothing imports this module).
"""

from sma_controller.experiments.runner import main

if __name__ == "__main__":
    raise SystemExit(main())
