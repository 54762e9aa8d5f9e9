"""The ground floor: what every other room may use and that uses none of them.

Defaults (one source for each constant), the error types, argument checks, output files and
folders written atomically, progress lines, background work, optional extras, memory estimates,
strict JSON and the parsing of vectors given as text.  Nothing here imports another subpackage of
:mod:`twip_codegen`.
"""
