"""Run the pour demo: ``python demos/pour.py --out DIR [--data FILE]`` (see robots/demos/pour.py)."""

import sys

from robots.demos.pour import main

if __name__ == "__main__":
    sys.exit(main())
