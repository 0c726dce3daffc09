"""Shared test set-up: figures are drawn off-screen."""

import matplotlib

matplotlib.use("Agg")
