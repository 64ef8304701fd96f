"""Suite-wide settings: one numba thread per test process.

CI runs the suite as ``pytest -n 2`` on two cores, so each worker (and every ``swarmcity``
process a test starts, through the environment) steps the pheromone maps on one thread rather
than two threads per worker on two cores. Set before numba is imported (numba reads it once).
Results do not depend on the thread count: ``tests/swarmcity/test_pheromone_threads.py`` runs
the threaded kernel on two threads in a process of its own.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
