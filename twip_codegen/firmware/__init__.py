"""Firmware: the exported C bundle (a host and an emulated Cortex-M4F check), the nxtOSEK drop-in
and their templates (``templates/``), with their budgets (size, stack, instructions).

The design decides the gains (:mod:`twip_codegen.control`); this room packages them.  Uses
:mod:`~twip_codegen.control`, :mod:`~twip_codegen.sim`, :mod:`~twip_codegen.model` and
:mod:`~twip_codegen.core`; never :mod:`~twip_codegen.studies` or :mod:`~twip_codegen.cli`.
"""
