"""``python -m sma_plant.hil``: the documented command, kept at its path.

The code lives in :mod:`sma_plant.board.hil`; import it from there (test_layout checks
that nothing imports this module).
"""

from sma_plant.board.hil import main

if __name__ == "__main__":
    raise SystemExit(main())
