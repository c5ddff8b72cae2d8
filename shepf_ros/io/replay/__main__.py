"""``python -m shepf_ros.io.replay``: the same as ``shepf-replay``."""
import sys

from shepf_ros.io.replay.cli import main

sys.exit(main())
