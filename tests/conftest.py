"""Suite-wide hooks.

The long checks (marked ``slow``) are collected first: ``pytest -n 2`` hands its first tests out
in turn, so each worker starts with a long one and the short tests even out the end, instead of
one worker running a two-minute check while the other has finished.
"""


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
