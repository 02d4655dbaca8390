"""``python -m sma_plant.board_config``: the documented command, kept at its path.

The code lives in :mod:`sma_plant.board.board_config`; import it from there (test_layout
checks that nothing imports this module).
"""

from sma_plant.board.board_config import main

if __name__ == "__main__":
    raise SystemExit(main())
