#!/usr/bin/env python3
"""Run the TCoPC ROS 2 node network (recorder, delay relay, remote nodes, hub) and record it.

    scripts/run_network.py --scenario paper-impulse --controller tcopc --duration 5 --out out/run1

See docs/ros.md and ``--help``. Stops every process it started (SIGINT, then
SIGTERM/SIGKILL after a timeout); non-zero exit if any process failed.
"""

import sys

from tcopc_ros.ros.runner import main

if __name__ == "__main__":
    sys.exit(main())
