"""Train, watch, evaluate and resume an agent from the command line (`python train.py --help`).

A thin shell: the command line and everything it does live in the `experiment` harness.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # before anything imports TensorFlow

from experiment.cli import main

if __name__ == "__main__":
    sys.exit(main())
