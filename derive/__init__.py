"""Development-time derivation of the TWIP model (SymPy) and its C code (CasADi).

``python -m derive`` (``make derive``) writes everything under ``generated/``.  Nothing in the
runtime package ``twip_codegen`` imports this package.
"""
