"""``python -m sma_ekf.bench``: the documented command, kept at its path.

The code lives in :mod:`sma_ekf.filter.bench`; import it from there (test_layout checks
that nothing imports this module).
"""

from sma_ekf.filter.bench import main

if __name__ == "__main__":
    raise SystemExit(main())
