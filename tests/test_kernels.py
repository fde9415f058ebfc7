"""The inline math kernels of the emitted right-hand side against libm (codegen/kernels.h).

Each kernel is compiled with the run part's flags and compared with glibc's libm over its
range and on both sides of its fallback edges (beyond an edge the result is libm's own)."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from nlgshimmy.codegen import build

WRAPPER = r"""
#include "kernels.h"
#define ONE(name, kernel) void k_##name(const double *x, double *k, double *r, long n) { \
  for (long i = 0; i < n; i++) { k[i] = kernel(x[i]); r[i] = name(x[i]); } }
ONE(sin, nlg_sin)
ONE(cos, nlg_cos)
ONE(atan, nlg_atan)
void k_pow(const double *x, const double *y, double *k, double *r, long n) {
  for (long i = 0; i < n; i++) { k[i] = nlg_pow(x[i], y[i]); r[i] = pow(x[i], y[i]); } }
/* a lane kernel (value, flag) beside its scalar kernel */
#define LANE(name, lane, kernel) void l_##name(const double *x, double *k, double *r, long *bad, \
  long n) { for (long i = 0; i < n; i++) { nlg_int b = 0; k[i] = lane(x[i], &b); bad[i] = b; \
  r[i] = kernel(x[i]); } }
LANE(sin_l, nlg_sin_l, nlg_sin)
LANE(cos_l, nlg_cos_l, nlg_cos)
LANE(sin_sl, nlg_sin_sl, nlg_sin)
LANE(cos_sl, nlg_cos_sl, nlg_cos)
LANE(atan_l, nlg_atan_l, nlg_atan)
"""
_D = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def kernels(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kernels")
    src, so = tmp / "wrap.c", tmp / "wrap.so"
    src.write_text(WRAPPER)
    cc = build.find_compiler()
    subprocess.run([cc, *build.CFLAGS, *build.RUN_CFLAGS, "-shared", f"-I{build.KERNELS.parent}",
                    "-o", str(so), str(src), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))

    def call(name, *args):
        args = [np.ascontiguousarray(a, dtype=float) for a in args]
        k, r = np.empty_like(args[0]), np.empty_like(args[0])
        getattr(lib, f"k_{name}")(*(a.ctypes.data_as(_D) for a in args), k.ctypes.data_as(_D),
                                  r.ctypes.data_as(_D), ctypes.c_long(args[0].size))
        return k, r

    def lane(name, x):
        x = np.ascontiguousarray(x, dtype=float)
        k, r, bad = np.empty_like(x), np.empty_like(x), np.zeros(x.size, dtype=np.int64)
        getattr(lib, f"l_{name}")(x.ctypes.data_as(_D), k.ctypes.data_as(_D), r.ctypes.data_as(_D),
                                  bad.ctypes.data_as(ctypes.c_void_p), ctypes.c_long(x.size))
        return k, r, bad

    call.lane = lane
    return call


def _ulps(k, r):
    return np.abs(k - r) / np.spacing(np.abs(r))


def _around(edges):
    """each edge and its neighbours up to 3 ulps either side, both signs"""
    e = np.asarray(edges, dtype=float)
    pts, up, down = [e], e, e
    for _ in range(3):
        up, down = np.nextafter(up, np.inf), np.nextafter(down, -np.inf)
        pts += [up, down]
    pts = np.concatenate(pts)
    return np.concatenate([pts, -pts])


@pytest.mark.parametrize("name", ["sin", "cos"])
def test_trig_kernels_within_one_ulp_of_libm(kernels, rng, name):
    x = np.concatenate([rng.uniform(-64, 64, 200_000), rng.uniform(-0.8, 0.8, 50_000),
                        # near the multiples of pi/2, where the reduction cancels
                        np.arange(-40, 41) * np.pi / 2 + rng.uniform(-1e-9, 1e-9, 81),
                        _around([np.pi / 4, 64.0, 1e-300, 5e-324])])
    k, r = kernels(name, x)
    fast = np.abs(x) <= 64
    assert _ulps(k[fast], r[fast]).max() <= 1.0
    # beyond the range (and at inf, NaN) the fallback is libm itself
    big = np.array([np.nextafter(64.0, np.inf), 65.0, 1e6, 1e300, np.inf, -np.inf, np.nan])
    kb, rb = kernels(name, big)
    np.testing.assert_array_equal(kb, rb)


def test_atan_kernel_within_one_ulp_of_libm(kernels, rng):
    x = np.concatenate([rng.uniform(-3, 3, 200_000), 10 ** rng.uniform(-30, 25, 50_000),
                        _around([2 ** -27, 0.4375, 0.6875, 1.1875, 2.4375, 2.0 ** 66])])
    k, r = kernels("atan", x)
    assert _ulps(k, r).max() <= 1.0
    kb, rb = kernels("atan", np.array([np.inf, -np.inf, np.nan]))
    np.testing.assert_array_equal(kb, rb)


def test_pow_kernel_accuracy_and_fallback(kernels, rng):
    x = 10 ** rng.uniform(-3, 3, 200_000)
    y = rng.uniform(-4, 4, x.size)
    k, r = kernels("pow", x, y)
    z = np.abs(y * np.log(x))
    inside = z <= 16
    rel = np.abs(k - r) / np.abs(r)
    assert np.all(rel[inside] <= (z[inside] + 2) * 2.0 ** -52)
    np.testing.assert_array_equal(k[~inside], r[~inside])  # beyond |y log x| = 16: libm
    # not correctly rounded: exp(y log x) misses exact results by its bound (10^2 by 1 ulp)
    kx, _ = kernels("pow", np.array([2.0, 10.0, 4.0, 1.0]), np.array([10.0, 2.0, 0.5, 7.3]))
    np.testing.assert_allclose(kx, [1024.0, 100.0, 2.0, 1.0], rtol=8 * 2.0 ** -52, atol=0)
    # the edge |y log x| = 16 from both sides
    xe = np.full(6, np.e)
    ye = np.array([np.nextafter(16, 0), 16.0, np.nextafter(16, 32), -16.0, np.nextafter(-16, 0),
                   np.nextafter(-16, -32)])
    ke, re_ = kernels("pow", xe, ye)
    assert np.all(np.abs(ke - re_) / re_ <= 18 * 2.0 ** -52)
    # outside the kernel's domain the fallback is libm's pow
    odd = (np.array([0.0, -2.0, -2.0, 1e-310, np.inf, np.nan, 2.0, 2.0]),
           np.array([1.5, 3.0, 0.5, 0.5, 2.0, 1.0, np.inf, np.nan]))
    ko, ro = kernels("pow", *odd)
    np.testing.assert_array_equal(ko, ro)


# the lane kernels' flags (codegen/kernels.h): NLG_BAD_LIBM, NLG_BAD_RANGE
_LIBM, _RANGE = 1, 2


@pytest.mark.parametrize("name, edge, flag", [("sin_l", 64.0, _LIBM), ("cos_l", 64.0, _LIBM),
                                               ("atan_l", 7.378697629483821e19, _LIBM),
                                               ("sin_sl", np.pi / 4, _RANGE), ("cos_sl", np.pi / 4, _RANGE)])
def test_lane_kernels_give_the_scalar_bits_and_flag_their_range(kernels, rng, name, edge, flag):
    """Within its range a lane kernel returns its scalar kernel's bits, unflagged; beyond it (and
    at NaN) it sets its flag: NLG_BAD_LIBM where the scalar kernel calls libm, NLG_BAD_RANGE where
    a small-angle kernel's argument left pi/4 (the run driver then uses the full kernels)."""
    top = min(edge, 64.0)
    x = np.concatenate([rng.uniform(-top, top, 100_000), rng.uniform(-0.8, 0.8, 20_000),
                        _around([np.pi / 4, np.nextafter(np.pi / 4, 1)]), _around([edge])])
    k, r, bad = kernels.lane(name, x)
    inside = np.abs(x) <= (np.float64(0.7853981633974483) if flag == _RANGE else edge)
    if name == "atan_l":
        inside = np.abs(x) < edge
    assert inside.sum() > 100_000 and (~inside).sum() >= 6
    np.testing.assert_array_equal(k[inside], r[inside])
    assert not bad[inside].any()
    assert np.all(bad[~inside] == flag)
    _, _, bn = kernels.lane(name, np.array([np.nan, np.inf, -np.inf]))
    assert np.all(bn == flag)
