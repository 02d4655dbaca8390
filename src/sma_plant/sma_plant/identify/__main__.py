"""``python -m sma_plant.identify``: its ``cli.main``."""

from sma_plant.identify.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
