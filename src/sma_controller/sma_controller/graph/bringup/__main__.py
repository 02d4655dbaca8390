"""``python -m sma_controller.graph.bringup``: its ``cli.main``."""

from sma_controller.graph.bringup.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
