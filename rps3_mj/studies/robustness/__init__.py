"""Robustness studies: Monte-Carlo draws and parameter sweeps over the closed loop."""
