"""Closed-loop tasks: rules and metrics on top of the shared perception chain.

- :mod:`sim.tasks.handover`: human-to-robot handover with the 7-DoF arm (success, drop, contact, timeout).
- :mod:`sim.tasks.teleop`: an avatar mirrors the human across a communication latency.
- :mod:`sim.tasks.perception` and :mod:`sim.tasks.perceiver`: perception (occlusion → predictor), its
  configuration and its step; :mod:`sim.tasks.forecast_log`: the open-loop forecast error.
- :mod:`sim.tasks.protocol`: the Task protocol every task implements; :mod:`sim.tasks.common`: what they share.
"""
