"""Suite-wide hooks.

The long checks (marked ``slow``) are collected first: ``pytest -n 2`` hands its first tests out
in turn, so each worker starts with a long one and the short tests even out the end, instead of
one worker running a two-minute check while the other has finished.

The property tests (hypothesis) draw the same examples on every run by default (profile
``repeatable``: derandomised, seeded by each test's own text), so a run of the suite on unchanged
code gives the same verdict, in CI as at a desk. ``HYPOTHESIS_PROFILE=explore`` draws new
examples on each run, to hunt for new failures; a failure it finds belongs in the test as an
``@example``.
"""

import os

from hypothesis import settings

settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
