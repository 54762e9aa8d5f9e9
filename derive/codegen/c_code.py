"""CasADi's C, written in double and float and post-processed: :func:`generate_c`.

Two precisions come from one source: ``double`` for simulation and ``float`` for microcontrollers,
where every maths call is made single-precision (``sinf``, ``cosf``, ...) and every literal a
``float`` (:func:`to_single_precision`).  The double C calls the hand-written ``twip_sin`` and
``twip_cos`` (:func:`one_sincos`), reads its inputs unchecked (:func:`required_inputs`) and builds
the simulation loops' RK4 steps for AVX2 too (:func:`hot_clones`); both are made clean under a
strict C99 build (:func:`strict_c`).  Each file starts with the provenance comment it is given.

Matrices cross the C interface flattened row-major (``A[6][6]`` is ``A[36]``, ``A[i][j]`` at
``6*i + j``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

__all__ = ["CFunction", "c_function", "generate_c", "to_single_precision", "one_sincos", "required_inputs",
           "hot_clones", "strict_c", "SINCOS_HEADER", "HOT_STEPS", "HOT_CLONES"]


@dataclass(frozen=True)
class CFunction:
    """One generated function and what its inputs and outputs mean (for the docs)."""

    function: ca.Function
    doc: str
    shapes: dict


def c_function(f: ca.Function, doc: str) -> CFunction:
    """``f`` with its doc line and the sizes of its inputs and outputs (by name)."""
    shapes = {f.name_in(i): f.size1_in(i) * f.size2_in(i) for i in range(f.n_in())}
    shapes.update({f.name_out(i): f.size1_out(i) * f.size2_out(i) for i in range(f.n_out())})
    return CFunction(f, doc, shapes)


_MATH = ("sin", "cos", "tan", "sqrt", "fabs", "fmin", "fmax", "exp", "log", "pow", "floor",
         "ceil", "fmod", "atan2", "asin", "acos", "atan", "sinh", "cosh", "tanh", "copysign")
_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d+(?:e[+-]?\d+)?)(?![\w.])")


def to_single_precision(code: str) -> str:
    """Make CasADi's float build single-precision throughout.

    CasADi writes ``sin``, ``fabs``, ... and double literals even with ``casadi_real=float``; on a
    Cortex-M4F each of those pulls in a software double routine.  This rewrites maths calls to their
    ``f`` forms and gives every floating literal an ``f`` suffix.
    """
    code = re.sub(r"(?<![\w.])(" + "|".join(_MATH) + r")\(", r"\1f(", code)
    return _LITERAL.sub(r"\1f", code)


SINCOS_HEADER = "twip_sincos.h"


def one_sincos(code: str) -> str:
    """Make CasADi's double C call ``twip_sin``/``twip_cos`` (``derive/templates/twip_sincos.h``).

    The lane kernel (:func:`derive.codegen.lanes.lane_kernel`) calls the same two functions, so
    that the scalar and the vectorised steps compute the same numbers bit for bit (libm's and
    libmvec's differ).
    """
    code = re.sub(r"(?<![\w.])(sin|cos)\(", r"twip_\1(", code)
    # TWIP_SINCOS_SCALAR: the scalar code's shortcut near zero (the same values; see the header).
    return code.replace("#include <math.h>\n", f'#include <math.h>\n#define TWIP_SINCOS_SCALAR 1\n'
                        f'#include "{SINCOS_HEADER}"\n', 1)


def required_inputs(code: str) -> str:
    """CasADi's reads of an input, ``arg[i]? arg[i][j] : 0`` (a NULL input reads as zeros), as
    ``arg[i][j]``: the readable wrappers (``twip.c``) pass every input, and the test of each read
    costs about 7 % of the scalar closed-loop step.  The values read are the same."""
    return re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", code)


# The steps of the compiled simulation loops (csrc/runtime.c): also built for AVX2 (hot_clones).
HOT_STEPS = ("rk4_step_prepared", "rk4_step_3d_prepared", "rk4_linear_step")

HOT_CLONES = """
/* The RK4 steps of the simulation loops also built for AVX2 on x86-64 Linux with GCC (function
 * multiversioning: the loader picks the build the CPU runs; TWIP_NO_CLONES: one build).  The same
 * IEEE operations in both (no contraction: -ffp-contract=off, and GCC's avx2 target has no FMA),
 * so the same numbers bit for bit on any CPU; VEX's three-operand form needs fewer register
 * copies: about 6 % of the scalar closed-loop period. */
#if defined(__x86_64__) && defined(__linux__) && defined(__GLIBC__) && defined(__GNUC__) && \\
    !defined(__clang__) && __GNUC__ >= 6 && !defined(TWIP_NO_CLONES)
#define TWIP_HOT_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define TWIP_HOT_CLONES
#endif
"""


def hot_clones(code: str, basename: str) -> str:
    """Mark the bodies of the :data:`HOT_STEPS` a file has (the model's, not the estimator's) in
    CasADi's double C with ``TWIP_HOT_CLONES`` (:data:`HOT_CLONES`, defined after the includes).
    Each body is the static function after the comment CasADi writes with the function's name;
    the code is otherwise unchanged."""
    marked = 0
    for step in HOT_STEPS:
        pattern = rf"(/\* {basename}_{step}:\([^\n]*\*/\n)static int (casadi_f\d+)\("
        code, n = re.subn(pattern, r"\1TWIP_HOT_CLONES static int \2(", code)
        marked += n
    if not marked:
        return code
    return code.replace(f'#include "{SINCOS_HEADER}"\n', f'#include "{SINCOS_HEADER}"\n{HOT_CLONES}', 1)


def strict_c(code: str) -> str:
    """Make CasADi's C clean under ``-std=c99 -Wall -Wextra -pedantic -Werror``.

    Possibly unused ``arg``, ``iw``, ``w``, ``mem`` parameters are voided, and the maths helpers CasADi leaves with
    external linkage become ``static`` (so two generated files never collide).
    """
    code = re.sub(r"^casadi_real (casadi_\w+)\(", r"static casadi_real \1(", code, flags=re.M)
    # casadi_fmin / casadi_fmax (the anti-windup's limits) by comparisons, not C99's fmin/fmax: on
    # the Cortex-M4F those are library calls (the nxtOSEK drop-in calls no libm beyond sinf, cosf,
    # sqrtf).  Equal for finite arguments, which the laws' NaN guard ensures before they run.
    code = re.sub(r"/\* Pre-c99 compatibility \*/\n#if __STDC_VERSION__ < 199901L\n  (return x[<>]y \? x : y;)\n"
                  r"#else\n  return fm(?:in|ax)f?\(x, y\);\n#endif\n", r"  \1\n", code)
    lines = []
    for line in code.splitlines():
        lines.append(line)
        m = re.match(r"^(?:static |CASADI_SYMBOL_EXPORT )[\w ]+?\b\w+\((.*)\)\s*\{$", line)
        if m:
            names = [a.split()[-1].lstrip("*") for a in m.group(1).split(",") if a.strip() != "void"]
            # arg too: a law that ignores its inputs (no control) never reads it.
            unused = [n for n in names if n in ("arg", "iw", "w", "mem")]
            if unused:
                lines.append("  " + " ".join(f"(void){n};" for n in unused))
    return "\n".join(lines) + "\n"


def generate_c(functions: list[CFunction], directory: Path, basename: str, real: str,
               header: str) -> list[Path]:
    """Write ``basename.c`` and ``basename.h`` with CasADi, then post-process them.

    Parameters
    ----------
    functions : list of CFunction
    directory : Path
    basename : str
        File base name; also CasADi's prefix for internal symbols.
    real : str
        ``"double"`` or ``"float"``.
    header : str
        Provenance comment put first in each file.
    """
    directory.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(basename + ".c", {"with_header": True, "casadi_real": real,
                                             "casadi_int": "int", "with_mem": False})
    for f in functions:
        gen.add(f.function)
    gen.generate(str(directory) + "/")
    written = []
    for suffix in (".c", ".h"):
        path = directory / (basename + suffix)
        code = path.read_text()
        if real == "float":
            code = to_single_precision(code)
            if suffix == ".c":     # the float wrappers pass every input too; on a soft-float
                code = required_inputs(code)   # target the tests cost a third of a law's code
        elif suffix == ".c":
            code = required_inputs(one_sincos(code))
        code = strict_c(code)
        if real != "float" and suffix == ".c":
            code = hot_clones(code, basename)
        path.write_text(header + code)
        written.append(path)
    return written
