"""The controllers.

LQR, the one receding-horizon controller for MPC and LMPC, safe sets
and the scenario that builds them for a track.
"""
