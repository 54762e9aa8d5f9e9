"""The call-to-call RK4 map of the identification model and its Jacobians, compiled once and cached.

CasADi's SX virtual machine evaluates the Jacobian of one RK4 call (about 10 000 instructions) at
about 12 ns an instruction: half a second for a 16 s log at every Newton iteration.  Generated as C
(:class:`casadi.CodeGenerator`), compiled by the compiler the runtime library uses
(:func:`twip_codegen.model.build._compiler`) into the toolkit's cache folder
(:func:`twip_codegen.model.cache.cache_dir`, keyed by a hash of the C text and the compiler), and
loaded with :func:`casadi.external`, it is about ten times faster.  The functions take the full
parameter vector ``p`` (the generated order), so one library serves every robot and every choice
of free parameters.

Functions (``substeps`` RK4 steps each): ``twip_id_step(x (6), u (2), h (1), p) -> x_next (6)`` and
``twip_id_step_jac(x, u, h, p) -> (d x_next/dx (6, 6), d x_next/dp (6, n_p))``.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca

from ..core.errors import BuildError
from .model import rk4_step

__all__ = ["step_functions"]


def _functions(n_p: int, substeps: int):
    xs, us, hs, ps = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("h"), ca.SX.sym("p", n_p)
    nxt = rk4_step(xs, us, ps, hs, substeps)
    step = ca.Function(f"twip_id_step{substeps}", [xs, us, hs, ps], [nxt])
    jac = ca.Function(f"twip_id_step_jac{substeps}", [xs, us, hs, ps], [ca.jacobian(nxt, xs), ca.jacobian(nxt, ps)])
    return step, jac


@lru_cache(maxsize=None)
def step_functions(n_p: int, substeps: int, compiled: bool = True):
    """``(step, step_jac)`` as CasADi Functions: loaded from the cached compiled library, or
    (``compiled=False``, or no C compiler) the SX functions themselves."""
    step, jac = _functions(n_p, substeps)
    if not compiled:
        return step, jac
    from ..model.build import _compiler, _compiler_key
    from ..model.cache import cache_dir
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("twip_id.c", {"with_header": False})
        gen.add(step)
        gen.add(jac)
        gen.generate(tmp + os.sep)
        text = (Path(tmp) / "twip_id.c").read_bytes()
    key = hashlib.sha256(_compiler_key().encode() + b"\0" + text).hexdigest()[:20]
    folder = cache_dir()
    target = folder / f"twip-identify-{key}.so"
    if not target.is_file():
        try:
            cc = _compiler()
        except BuildError:
            return step, jac
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            src = Path(tmp) / "twip_id.c"
            src.write_bytes(text)
            out = Path(tmp) / target.name
            run = subprocess.run([*cc, "-O1", "-fPIC", "-shared", str(src), "-o", str(out), "-lm"],
                                 capture_output=True, text=True)
            if run.returncode != 0:
                raise BuildError(f"compiling the identification model failed: {run.stderr.strip().splitlines()[-1:]}")
            os.replace(out, target)           # atomic: a concurrent run finds the whole file or none
    # the step stays SX (cheap, and differentiable where CasADi asks for it, e.g. the final
    # multipliers); its Jacobian, evaluated at every iteration, is the compiled one
    return step, ca.external(jac.name(), str(target))
