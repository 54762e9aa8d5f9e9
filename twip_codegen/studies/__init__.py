"""Studies over designed controllers: the paper's comparison and its verdicts, disturbance
margins, the robustness study (Dask), the sensor-level tables and the report with its figures.

Uses :mod:`~twip_codegen.control`, :mod:`~twip_codegen.sim`, :mod:`~twip_codegen.model` and
:mod:`~twip_codegen.core`; never :mod:`~twip_codegen.firmware` or :mod:`~twip_codegen.cli`.
"""
