"""Run the draw demo (the main job): ``python demos/draw.py --out DIR [--shape Sshape]`` (see robots/demos/draw.py)."""

import sys

from robots.demos.draw import main

if __name__ == "__main__":
    sys.exit(main())
