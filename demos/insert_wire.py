"""Run the insert_wire demo: ``python demos/insert_wire.py --out DIR [--data FILE]`` (see robots/demos/insert_wire.py)."""

import sys

from robots.demos.insert_wire import main

if __name__ == "__main__":
    sys.exit(main())
