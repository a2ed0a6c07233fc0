"""Compiled rotation helpers shared by the sensor models and the filter kernel (numba, ``cache=True``).

``skew(v)`` is ``[v]_x``; ``exp_so3(phi)`` the Rodrigues exponential; ``yaw_jacobian(R)`` the derivative of the
ZYX yaw with respect to the attitude error in ``n`` (``(tan(pitch) cos(yaw), tan(pitch) sin(yaw), 1)``, Fossen
2011, eq. 2.41 written for a perturbation in ``n``); ``wrap_angle(a)`` wraps to ``[-pi, pi)``. One copy each: the
kernel of :mod:`auvnav.fusion` and the models of this package call these.

``mat_mul(A, B)`` (``A @ B``), ``mat_mul_t(A, B)`` (``A @ B.T``), ``mat_vec(A, x)`` (``A @ x``) and
``mat_t_vec(A, x)`` (``A.T @ x``) are the small-matrix products of the kernel and the models as plain loops over
C-contiguous float64 arrays (they return new arrays): numba lowers ``@`` to a BLAS call with its layout, shape and
error checks, generated again in every function that uses it, much of the first-run compile time; the loops
compile once (one signature each) and are as fast at these sizes (3 to a few tens). The sums run in a different
order than BLAS's, so results differ from ``@`` in the last bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["exp_so3", "mat_mul", "mat_mul_t", "mat_t_vec", "mat_vec", "skew", "wrap_angle", "yaw_jacobian"]

# helpers called from compiled code only: no Python (nor C) entry point is generated for them
_inner = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)


@_inner
def mat_mul(A, B):
    """``A @ B`` (n, q) of ``A`` (n, m) and ``B`` (m, q) by loops (zero entries of ``A`` skipped)."""
    n = A.shape[0]
    m = A.shape[1]
    q = B.shape[1]
    C = np.zeros((n, q))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                for j in range(q):
                    C[i, j] += a * B[k, j]
    return C


@_inner
def mat_mul_t(A, B):
    """``A @ B.T`` (n, q) of ``A`` (n, m) and ``B`` (q, m) by loops."""
    n = A.shape[0]
    m = A.shape[1]
    q = B.shape[0]
    C = np.empty((n, q))
    for i in range(n):
        for j in range(q):
            s = 0.0
            for k in range(m):
                s += A[i, k] * B[j, k]
            C[i, j] = s
    return C


@_inner
def mat_vec(A, x):
    """``A @ x`` (n,) of ``A`` (n, m) and ``x`` (m,) by loops."""
    n = A.shape[0]
    m = A.shape[1]
    y = np.empty(n)
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[i, k] * x[k]
        y[i] = s
    return y


@_inner
def mat_t_vec(A, x):
    """``A.T @ x`` (m,) of ``A`` (n, m) and ``x`` (n,) by loops."""
    n = A.shape[0]
    m = A.shape[1]
    y = np.zeros(m)
    for k in range(n):
        for i in range(m):
            y[i] += A[k, i] * x[k]
    return y


@njit(cache=True, no_cfunc_wrapper=True)
def skew(v):
    """``[v]_x`` (3, 3) of a 3-vector."""
    K = np.zeros((3, 3))
    K[0, 1] = -v[2]
    K[0, 2] = v[1]
    K[1, 0] = v[2]
    K[1, 2] = -v[0]
    K[2, 0] = -v[1]
    K[2, 1] = v[0]
    return K


@njit(cache=True, no_cfunc_wrapper=True)
def exp_so3(phi):
    """Rotation matrix (3, 3) of the rotation vector ``phi`` (Rodrigues; series below 1e-6 rad)."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if th2 < 1e-12:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    # I + a [phi]_x + b [phi]_x^2, with [phi]_x^2 = phi phi^T - |phi|^2 I written out
    x, y, z = phi[0], phi[1], phi[2]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[0, 1] = -a * z + b * x * y
    R[0, 2] = a * y + b * x * z
    R[1, 0] = a * z + b * x * y
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[1, 2] = -a * x + b * y * z
    R[2, 0] = -a * y + b * x * z
    R[2, 1] = a * x + b * y * z
    R[2, 2] = 1.0 - b * (x * x + y * y)
    return R


@njit(cache=True, no_cfunc_wrapper=True)
def yaw_jacobian(R_nb):
    """Derivative (3,) of the ZYX yaw of ``R_nb`` with respect to the attitude error in ``n``."""
    psi = math.atan2(R_nb[1, 0], R_nb[0, 0])
    s = -R_nb[2, 0]
    if s > 1.0:
        s = 1.0
    if s < -1.0:
        s = -1.0
    t = math.tan(math.asin(s))
    out = np.empty(3)
    out[0] = t * math.cos(psi)
    out[1] = t * math.sin(psi)
    out[2] = 1.0
    return out


@njit(cache=True, no_cfunc_wrapper=True)
def wrap_angle(a):
    """``a`` wrapped to ``[-pi, pi)``, rad."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
