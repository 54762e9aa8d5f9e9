"""The robot and its model: robot files and their keys, the plant (eqs. 12 and 14 through the
generated C), the generated tree, the native loader and its C runtime (``csrc/``), linear stability
and the integration rule, the wheel contact model of the 3-D plant.

Uses :mod:`twip_codegen.core` only.
"""
