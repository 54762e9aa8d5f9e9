"""The scalar shortcut of twip_sin and twip_cos (``TWIP_SINCOS_SCALAR`` in generated/c/twip_sincos.h)
against the branch-free path the lanes keep, bit for bit.

The generated scalar C (twip_cas.c) defines ``TWIP_SINCOS_SCALAR``: where the nearest multiple of
pi/2 is 0 it skips the reduction and the quadrant's selects and evaluates the kernels of
``(x + 0.0, 0.0)``, the values the reduction gives there.  Two computations of the same header: the
shortcut in a scalar loop with the runtime library's flags (``native.CFLAGS``), and the branch-free
functions in a ``#pragma omp simd`` loop in every lane build (``native.lane_builds()``, vectorised),
plus the branch-free functions in a scalar loop.  Tolerance: none (the bits of every result,
signed zeros and NaN included), over the arguments that take the shortcut, both sides of where it
stops (x = +-pi/4 about), and the special values.
"""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from twip_codegen.model import native
from twip_codegen.model.generated import generated_dir

from .conftest import require_tool

SOURCE = r"""
#include "twip_sincos.h"
void NAME(int n, const double *x, double *s, double *c) {
    int k;
#ifdef LANES
#pragma omp simd
#endif
    for (k = 0; k < n; ++k) {
        s[k] = twip_sin(x[k]);
        c[k] = twip_cos(x[k]);
    }
}
"""


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """{name: function}: the shortcut (scalar), the branch-free scalar loop, and each lane build."""
    cc = require_tool("gcc")
    tmp = tmp_path_factory.mktemp("sincos")
    src = tmp / "sincos.c"
    src.write_text(SOURCE)
    scalar_flags = [f for f in native.CFLAGS if f not in ("-shared", "-pthread")]
    variants = {"shortcut": [*scalar_flags, "-DTWIP_SINCOS_SCALAR=1"], "branch_free": scalar_flags}
    for n, flags in enumerate(native.lane_builds()):
        variants[f"lanes{n}"] = [*flags, "-std=c99", "-fPIC", "-DLANES"]
    objects = []
    for name, flags in variants.items():
        obj = tmp / f"{name}.o"
        proc = subprocess.run([cc, *flags, f"-DNAME={name}", "-I", str(generated_dir() / "c"), "-c", str(src),
                               "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        objects.append(str(obj))
    lib = tmp / "libsincos.so"
    subprocess.run([cc, "-shared", *objects, "-lm", "-o", str(lib)], check=True)
    so = ctypes.CDLL(str(lib))
    return {name: getattr(so, name) for name in variants if _runs_here(variants[name])}


def _runs_here(flags) -> bool:
    """This CPU executes a build with these flags (AVX2, AVX-512: as the runtime's dispatch)."""
    from numpy._core._multiarray_umath import __cpu_features__ as cpu
    need = {"-mavx2": "AVX2", "-mavx512f": "AVX512F"}
    return all(cpu.get(need[f], False) for f in flags if f in need)


def _run(fn, x):
    x = np.ascontiguousarray(x, dtype=float)
    s, c = np.empty_like(x), np.empty_like(x)
    fn(len(x), native.as_double_ptr(x), native.as_double_ptr(s), native.as_double_ptr(c))
    return s, c


def _arguments():
    rng = np.random.default_rng(12)
    edge = np.pi / 4
    near_edge = [np.nextafter(sign * edge, toward) for sign in (-1, 1) for toward in (-np.inf, np.inf)]
    walk = [v for a in near_edge for v in a + np.arange(-64, 65) * np.spacing(edge)]
    tiny = 10.0 ** -np.arange(1.0, 320.0, 3.0)
    return np.concatenate([
        np.linspace(-1.0, 1.0, 20001), rng.uniform(-2, 2, 20000), near_edge, walk,
        tiny, -tiny, [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, np.inf, -np.inf, np.nan],
        rng.uniform(-1e5, 1e5, 2000)])


def test_the_scalar_shortcut_equals_the_branch_free_path_bit_for_bit(builds):
    x = _arguments()
    ref_s, ref_c = _run(builds["branch_free"], x)
    for name, fn in builds.items():
        s, c = _run(fn, x)
        for got, ref in ((s, ref_s), (c, ref_c)):
            differ = got.view(np.uint64) != ref.view(np.uint64)
            assert not differ.any(), (name, x[differ][:5])
    # the shortcut is taken for most of these (|x| < pi/4 about) and the signed zeros come out as
    # the reduction leaves them: sin(-0) is +0 on both paths
    assert np.mean(np.abs(x) < np.pi / 4) > 0.5
    s, _ = _run(builds["shortcut"], np.array([-0.0]))
    assert np.signbit(s[0]) == np.signbit(ref_s[np.flatnonzero((x == 0) & np.signbit(x))[0]])


def test_the_generated_scalar_code_takes_the_shortcut_and_the_lanes_do_not():
    c_dir = generated_dir() / "c"
    header = (c_dir / "twip_sincos.h").read_text()
    assert "#if defined(TWIP_SINCOS_SCALAR)" in header
    for scalar in ("twip_cas.c", "twip_est_cas.c"):
        text = (c_dir / scalar).read_text()
        if "twip_sincos.h" in text:
            assert text.index("#define TWIP_SINCOS_SCALAR") < text.index('#include "twip_sincos.h"'), scalar
    for lanes in ("twip_lanes.c", "twip_lanes_3d.c"):
        assert "TWIP_SINCOS_SCALAR" not in (c_dir / lanes).read_text(), lanes
