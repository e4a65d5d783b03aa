"""Robustness studies: Monte-Carlo draws and parameter sweeps over the closed loop."""

__all__: list[str] = []  # the modules of the layer are the public face (rps3_mj.public)
