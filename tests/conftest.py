"""Shared test set-up: figures are drawn off-screen; property tests draw the same examples.

Hypothesis runs derandomized by default (profile ``ci``), so a CI run cannot turn red on an
example no earlier run drew; ``HYPOTHESIS_PROFILE=explore`` draws new examples each run.
"""

import os

import matplotlib
from hypothesis import settings

matplotlib.use("Agg")

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
