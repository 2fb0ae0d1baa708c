"""Run the pick_and_place demo: ``python demos/pick_and_place.py --out DIR [--data FILE]`` (see robots/demos/pick_and_place.py)."""

import sys

from robots.demos.pick_and_place import main

if __name__ == "__main__":
    sys.exit(main())
