"""Regenerate the synthetic pose recordings shipped in robots/demos/data/ (see robots/synthetic_tasks.py).

The recordings are synthetic: the simulated Baxter arm is driven through each task with
minimum-jerk (human-like) speed profiles, perturbed key poses and durations, a slow tremor
and sensor noise, and its gripper poses are recorded.

    python demos/record_tasks.py --out robots/demos/data
"""

import sys

from robots.synthetic_tasks import main

if __name__ == "__main__":
    sys.exit(main())
