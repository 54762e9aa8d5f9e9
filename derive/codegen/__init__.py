"""SymPy -> CasADi -> C, in double and float, with provenance headers.

The derived SymPy expressions are translated node by node into CasADi SX (never re-typed).  The
integrator and the closed-loop step are composed in CasADi from the translated functions.  Two
precisions come from one source: ``double`` for simulation and ``float`` for microcontrollers, where
every maths call is made single-precision (``sinf``, ``cosf``, ...) and every literal a ``float``.

Matrices cross the C interface flattened row-major (``A[6][6]`` is ``A[36]``, ``A[i][j]`` at
``6*i + j``).  The modules, each importing only modules listed before it:

- :mod:`~derive.codegen.translate`: SymPy -> CasADi SX, row-major flattening, the RK4 step, the
  prepared split;
- :mod:`~derive.codegen.c_code`: :class:`~derive.codegen.c_code.CFunction` and
  :func:`~derive.codegen.c_code.generate_c` (CasADi's C in both precisions, post-processed);
- :mod:`~derive.codegen.lanes`: structure-of-arrays loops around scalar CasADi bodies;
- :mod:`~derive.codegen.planar`: the planar model's solved dynamics;
- :mod:`~derive.codegen.physics3d`: the ``physics-3d`` functions, the energies, ``twip_lanes_3d.c``;
- :mod:`~derive.codegen.law_functions`: each law of :data:`derive.laws.registry.LAWS` in CasADi;
- :mod:`~derive.codegen.functions`: :func:`~derive.codegen.functions.build_functions`, every
  function of ``twip_cas``;
- :mod:`~derive.codegen.estimator`: the estimator's C, ``twip_balance.c`` and ``twip_est_lanes.c``.

This package file imports nothing (``python -m derive`` calls the modules).
"""
