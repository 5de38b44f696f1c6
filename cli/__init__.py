"""The `sgmorph` command line."""

import os

# OpenMP reads its wait policy once, when torch loads it, so it is set before any command imports
# torch: PASSIVE threads sleep at a barrier instead of spinning, and do not steal the core of a
# thread that another process has delayed (docs/benchmarks.md, row "Threads under load").
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
