"""Simulation: the closed loop (batched, in compiled lanes), the sensor-level loop with its
estimator, response metrics, driving references, conversions to python-control and plots of a
result.

A controller enters through the law ABI (:class:`twip_codegen.control.law.ControlLaw` structs);
nothing here imports :mod:`twip_codegen.control`.  Uses :mod:`~twip_codegen.model` and
:mod:`~twip_codegen.core`.
"""
