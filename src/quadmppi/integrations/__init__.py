"""Adapters that run quadmppi's controllers inside other simulators.

- `quadmppi.integrations.rotorpy`: MPPI as a RotorPy controller (``update(t, state,
  flat_output)`` returning the ``cmd_ctbr`` control dict), RotorPy's vehicle parameter dicts
  as `VehicleParams`, RotorPy's trajectories as quadmppi `Trajectory` objects. RotorPy itself
  is an optional dependency (``pip install .[rotorpy]``); the conversions import without it.

Nothing here is imported by ``import quadmppi``: import the submodule you need.
"""
