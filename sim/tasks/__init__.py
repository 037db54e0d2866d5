"""Closed-loop tasks: rules and metrics on top of the shared perception chain.

- :mod:`sim.tasks.handover`: human-to-robot handover with the 7-DoF arm (success, drop, contact, timeout).
- :mod:`sim.tasks.teleop`: an avatar mirrors the human across a communication latency.
- :mod:`sim.tasks.common`: perception (occlusion → predictor) and the open-loop forecast log.
"""
