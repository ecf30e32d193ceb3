import os
import sys

import torch as th

sys.path.insert(0, os.path.dirname(__file__))

# pytest-xdist runs one test process per core: each gets one torch thread, or their OpenMP threads would
# oversubscribe the cores (and spin-wait), which slows training tests many times over.
th.set_num_threads(1)
