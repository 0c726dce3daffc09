"""Shared test set-up: figures are drawn off-screen; property tests draw the same examples.

Hypothesis runs derandomized by default (profile ``ci``), so a CI run cannot turn red on an
example no earlier run drew; ``HYPOTHESIS_PROFILE=explore`` draws new examples each run.
The ``never_run`` fixture is the command's refusal tests' proof that no work started.
"""

import importlib
import os

import matplotlib
import pytest
from hypothesis import settings

matplotlib.use("Agg")

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def never_run(monkeypatch):
    """Every subcommand's ``command`` replaced by one that fails the test if called.

    Returns the list of the calls' keyword arguments (empty when no work started).
    """
    from snmm_swarm.cli import SUBCOMMANDS

    calls = []

    def refuse(*args, **kwargs):
        calls.append(kwargs)
        raise AssertionError("the work started")

    for module_name in SUBCOMMANDS.values():
        monkeypatch.setattr(importlib.import_module(module_name), "command", refuse)
    return calls
