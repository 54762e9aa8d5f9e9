"""The controller's equations as SymPy expressions: each control law once, and the state estimator.

- :mod:`~derive.laws.law`: what a generated law is (:class:`~derive.laws.law.Law`, its constants,
  the anti-windup rule);
- :mod:`~derive.laws.smc`, :mod:`~derive.laws.ismc`, :mod:`~derive.laws.sta`,
  :mod:`~derive.laws.state_feedback`: one module per law, next to its equations;
- :mod:`~derive.laws.registry`: :data:`~derive.laws.registry.LAWS`, the list every generated file
  iterates over (the position is the C kind number);
- :mod:`~derive.laws.estimator`: the sensor-level state estimator.

Nothing here knows CasADi or C: :mod:`derive.codegen` translates these expressions.  This package
file imports nothing, so that importing one law never runs the others.
"""
