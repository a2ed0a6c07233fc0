"""Rauch-Tung-Striebel smoother over the error-state (feedback) Kalman filter.

The forward filter stores, for every epoch ``k``, its posterior nominal state ``x+_k`` and covariance ``P+_k``,
the predicted nominal ``x-_{k+1}`` and covariance ``P-_{k+1}`` and the segment transition ``Phi_k``. Backwards
(Rauch, Tung, Striebel, AIAA J. 3(8), 1965; the error-state form of Sola 2017, Section 7, and of Groves 2013,
Section 3.4.3)::

    C_k    = P+_k Phi_k^T (P-_{k+1})^-1
    dx_k   = C_k (x^s_{k+1} [-] x-_{k+1})          # [-]: difference on the state manifold (left error in n)
    x^s_k  = x+_k [+] dx_k
    P^s_k  = P+_k + C_k (P^s_{k+1} - P-_{k+1}) C_k^T

Clone states of the relative-motion updates are marginalised out (only the base states are smoothed), which is
the usual approximation for a delayed-state filter; the forward filter is not touched, so it stays causal.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..types import Trajectory

__all__ = ["log_so3", "rts_smooth"]

F64 = NDArray[np.float64]


def log_so3(M: F64) -> F64:
    """Rotation vector (3,) of a rotation matrix (3, 3), rad."""
    return Rotation.from_matrix(M).as_rotvec()


def rts_smooth(
    t: F64,
    pos_n: F64,
    vel_n: F64,
    R_nb: F64,
    accel_bias: F64,
    gyro_bias: F64,
    extra: F64,
    P_post: F64,
    P_prior: F64,
    Phi: F64,
    x_prior: F64,
    R_prior: F64,
    *,
    name: str = "smoothed",
) -> Trajectory:
    """Smooth a stored forward pass (see the module docstring); returns the smoothed Trajectory.

    Parameters
    ----------
    t : ndarray, shape (S + 1,)
        Epoch times, s.
    pos_n, vel_n, accel_bias, gyro_bias : ndarray, shape (S + 1, 3)
        Posterior nominal states.
    R_nb : ndarray, shape (S + 1, 3, 3)
        Posterior attitudes.
    extra : ndarray, shape (S + 1, E)
        Posterior optional states (additive).
    P_post, P_prior : ndarray, shape (S + 1, n, n)
        Posterior and predicted covariances (``P_prior[0]`` unused).
    Phi : ndarray, shape (S, n, n)
        Segment transitions.
    x_prior : ndarray, shape (S + 1, 12)
        Predicted nominal (position, velocity, accelerometer bias, gyro bias).
    R_prior : ndarray, shape (S + 1, 3, 3)
        Predicted attitudes.
    """
    from ._kernel import rts_loop

    xs = np.ascontiguousarray(np.concatenate([pos_n, vel_n, accel_bias, gyro_bias], axis=1))
    Rs = np.ascontiguousarray(R_nb).copy()
    es = np.ascontiguousarray(extra).copy()
    Ps = np.ascontiguousarray(P_post).copy()
    args = (xs, Rs, es, extra, P_post, P_prior, Phi, x_prior, R_prior, Ps)
    # one numba signature whatever the state size: C-contiguous writable arrays (see filter._fixed)
    rts_loop(*(np.require(a, requirements=("C", "A", "W")) for a in args))
    return Trajectory(
        np.asarray(t).copy(),
        xs[:, 0:3],
        Rotation.from_matrix(Rs),
        vel_n=xs[:, 3:6],
        pos_cov_n=Ps[:, 0:3, 0:3],
        vel_cov_n=Ps[:, 3:6, 3:6],
        att_cov=Ps[:, 6:9, 6:9],
        name=name,
    )
