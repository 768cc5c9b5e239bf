"""Scenario files shipped with the package (``default.yaml``, ``smoke.yaml``); see ``restaurant.scenario``."""
