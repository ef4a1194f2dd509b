"""The physical problem: drone model, tracks, centreline geometry, waypoints, closed loop.

Imports nothing of qpbench above :mod:`qpbench.errors` (the formulation layer is below it).
"""
