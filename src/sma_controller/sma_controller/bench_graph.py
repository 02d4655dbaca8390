"""``python -m sma_controller.bench_graph``: the documented command, kept at its path.

The code lives in :mod:`sma_controller.graph.bench`; import it from there (test_layout
checks that nothing imports this module).
"""

from sma_controller.graph.bench import main

if __name__ == "__main__":
    raise SystemExit(main())
