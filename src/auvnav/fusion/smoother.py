"""Rauch-Tung-Striebel smoother over the error-state (feedback) Kalman filter, clones of the relative motions included.

The forward filter stores, for every epoch ``k``, its posterior nominal state ``x+_k`` and the base block of its
covariance ``P+_k``, the predicted nominal ``x-_{k+1}`` and covariance ``P-_{k+1}`` and the segment transition
``Phi_k``. Backwards (Rauch, Tung, Striebel, AIAA J. 3(8), 1965; Sarkka, *Bayesian Filtering and Smoothing*, 2013,
Theorem 8.2; the error-state form of Sola 2017, Section 7, and of Groves 2013, Section 3.4.3)::

    C_k    = P+_k Phi_k^T (P-_{k+1})^-1
    dx_k   = C_k (x^s_{k+1} [-] x-_{k+1})          # [-]: difference on the state manifold (left error in n)
    x^s_k  = x+_k [+] dx_k
    P^s_k  = P+_k + C_k (P^s_{k+1} - P-_{k+1}) C_k^T

That recursion is exact only for a Markov state. A relative motion (sonar, camera, their loop closures) is a
measurement of the state at its end *and* of a stochastic clone of the state at its start (stochastic cloning,
Roumeliotis & Burdick, ICRA 2002; the MSCKF's clones, Mourikis & Roumeliotis, ICRA 2007): the base state alone is
not Markov while a clone lives, and smoothing the base block alone counts a loop closure's information a second time,
as absolute position (a revisit could then make the start better known than its prior). So the smoother here runs
the RTS recursion over the augmented state ``y_k = [x_k; c]`` (the clones alive at the end of epoch ``k``), whose
clones have the identity as transition and no process noise, which gives the augmented gain the form
``[[G_xx, G_xc], [0, I]]``: a clone's smoothed value is the same over its whole life, and where it was taken (the
augmentation ``[x_j; T x_j]``, a transition with no noise and a singular predicted covariance) it *is* the smoothed
base state's ``T x_j``, by conditioning on it exactly (no inverse of that singular covariance is formed).

The filter keeps only the base block of each covariance, so the clones' part is reconstructed from the stored base
history (the forward half of ``auvnav.fusion._kernel.clones_smooth``), in the form ``c | x_k, Z_k ~ N(ch_k + M_k (x_k
[-] x+_k), Sig_k)``: a base-state measurement leaves that conditional as it is (it is independent of ``c`` given
``x_k``), propagation carries it over the base state's backward conditional (``M <- M C_k``, ``Sig <- Sig + M L_k
M^T`` with ``L_k = P+_k - C_k Phi_k P+_k``), a relative motion conditions it (a 3-row update given ``x``), a drop
marginalises it, a new clone enters with ``M = T``, ``Sig = 0``. The backward step conditions the base state's
backward conditional ``x_k | x_{k+1} ~ N(x+_k + C_k d, L_k)`` on the clones (``Sig_k + M_k L_k M_k^T = Sig`` of ``c |
x_{k+1}``) and carries the smoothed joint covariance of the base state and the clones; a dropped clone comes back by
its regression on the base state and the others where it was dropped. For a linear-Gaussian model the result is the
batch (dense joint Gaussian) posterior (``tests/test_fusion_rts_relative.py``). A clone is kept as its x, y and yaw
errors (``T``), all that the planar relative-motion model reads of it.

The relative motions are relinearised at the filter's prediction of their end epoch and the posterior of their
clone's epoch (the filter used its state just before each update, a few mm and mrad away). Gate lock-outs (which
re-initialise states in the filter, clones included) are taken as the base history has them; the clones'
correlation that a lock-out cut is not cut here. Without relative motions the pass is the base-state recursion,
unchanged. The forward filter is not touched, so it stays causal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..types import Trajectory

__all__ = ["CloneHistory", "clone_history", "log_so3", "rts_smooth"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def log_so3(M: F64) -> F64:
    """Rotation vector (3,) of a rotation matrix (3, 3), rad."""
    return Rotation.from_matrix(M).as_rotvec()


@dataclass(frozen=True)
class CloneHistory:
    """What the filter did with its clones, for the smoother (see :func:`clone_history`).

    Attributes
    ----------
    created : ndarray of int, shape (C,)
        Epoch at which each clone was taken, ascending (clone ``c`` is the ``c``-th taken).
    dropped : ndarray of int, shape (C,)
        Epoch after whose events each clone was dropped (``> created``), or the number of epochs when never.
    rel_epoch, rel_clone, rel_row : ndarray of int, shape (R,)
        The accepted relative motions in epoch order: epoch, clone, row of ``delta`` / ``cov`` / ``scale_index``.
    delta : ndarray, shape (N, 3)
        Measured relative motions (dx, dy m; dyaw rad) of every row.
    cov : ndarray, shape (N, 3, 3)
        Their covariances.
    scale_index : ndarray of int, shape (N,)
        State index of each row's relative-scale state, or -1.
    """

    created: I64
    dropped: I64
    rel_epoch: I64
    rel_clone: I64
    rel_row: I64
    delta: F64
    cov: F64
    scale_index: I64


def clone_history(
    ev_epoch: I64,
    ev_type: I64,
    ev_idx: I64,
    ev_status: I64,
    rel_clone: I64,
    clone_uses: I64,
    delta: F64,
    cov: F64,
    scale_index: I64,
    n_epochs: int,
) -> CloneHistory | None:
    """The :class:`CloneHistory` of a filter run from its event table and statuses (``None`` without clones).

    A clone is taken at its ``EV_CLONE`` event and dropped after the events of the epoch where the last relative
    motion that uses it was processed (accepted or refused), as :func:`auvnav.fusion._kernel.filter_loop` does;
    one that some use never reached (``ST_NO_CLONE``) is kept to the end.
    """
    from . import _kernel as K

    ev_epoch, ev_type, ev_idx, ev_status = (np.asarray(a, np.int64) for a in (ev_epoch, ev_type, ev_idx, ev_status))
    sel = np.flatnonzero(ev_type[: ev_status.size] == K.EV_CLONE)
    if sel.size == 0:
        return None
    o = np.argsort(ev_epoch[sel], kind="stable")
    created = ev_epoch[sel][o]
    new_id = np.full(int(ev_idx[sel].max()) + 1, -1, np.int64)
    new_id[ev_idx[sel][o]] = np.arange(sel.size)
    rel = np.flatnonzero(ev_type[: ev_status.size] == K.EV_REL)
    st = ev_status[rel]
    proc = rel[st != K.ST_NO_CLONE]
    cid = new_id[np.asarray(rel_clone, np.int64)[ev_idx[proc]]]
    used = np.bincount(cid, minlength=sel.size)
    last = np.full(sel.size, -1, np.int64)
    np.maximum.at(last, cid, ev_epoch[proc])
    uses = np.zeros(sel.size, np.int64)
    uses[new_id[new_id >= 0]] = np.asarray(clone_uses, np.int64)[np.flatnonzero(new_id >= 0)]
    dropped = np.where((used == uses) & (last >= 0), last, n_epochs)
    acc = rel[np.isin(st, (K.ST_OK, K.ST_FORCED, K.ST_RECOVERED))]
    return CloneHistory(
        created=np.ascontiguousarray(created),
        dropped=np.ascontiguousarray(dropped),
        rel_epoch=np.ascontiguousarray(ev_epoch[acc]),
        rel_clone=np.ascontiguousarray(new_id[np.asarray(rel_clone, np.int64)[ev_idx[acc]]]),
        rel_row=np.ascontiguousarray(ev_idx[acc]),
        delta=np.ascontiguousarray(delta, np.float64),
        cov=np.ascontiguousarray(cov, np.float64),
        scale_index=np.ascontiguousarray(scale_index, np.int64),
    )


def relative_blocks(
    clones: CloneHistory, pos_n: F64, R_nb: F64, x_prior: F64, R_prior: F64, extra: F64
) -> tuple[F64, F64, F64, F64]:
    """The accepted relative motions linearised where the smoother linearises them.

    At the clone's posterior nominal (where it was taken) and the prediction of the end epoch, the relative-scale
    states at their prediction: the filter's block (``_kernel._ev_rel``: the model of
    :func:`auvnav.sensors.relative.relative_motion_model`, its planar part times ``1 + s`` when the source has a
    scale state ``s``). Returns the residuals (R, 3; yaw wrapped), the Jacobians on the base state (R, 3, n) and on
    the clone's x, y and yaw errors (R, 3, 3), and the yaw gradient of each clone's reference attitude (C, 3).
    """
    from ..sensors._so3 import yaw_jacobian
    from ..sensors.relative import relative_motion_model

    n = 15 + extra.shape[1]
    nr = clones.rel_epoch.size
    r = np.zeros((nr, 3))
    Hx = np.zeros((nr, 3, n))
    Hc = np.zeros((nr, 3, 3))
    j0 = np.array([yaw_jacobian(np.ascontiguousarray(R_nb[e])) for e in clones.created]).reshape(-1, 3)
    for q in range(nr):
        e1, c, row = int(clones.rel_epoch[q]), int(clones.rel_clone[q]), int(clones.rel_row[q])
        e0 = int(clones.created[c])
        hr, H0p, H0a, H1p, H1a = (
            np.array(a)
            for a in relative_motion_model(
                np.ascontiguousarray(pos_n[e0]),
                np.ascontiguousarray(R_nb[e0]),
                np.ascontiguousarray(x_prior[e1, 0:3]),
                np.ascontiguousarray(R_prior[e1]),
            )
        )
        H = np.zeros((3, n))
        H[:, 0:3], H[:, 6:9] = H1p, H1a
        # the clone's (x, y) columns, and its attitude columns (proportional to the yaw gradient) on its yaw
        hc = np.c_[H0p[:, 0:2], H0a @ j0[c] / float(j0[c] @ j0[c])]
        si = int(clones.scale_index[row])
        if si >= 0:
            ks = 1.0 + extra[e1 - 1, si - 15]
            H[0:2] *= ks
            hc[0:2] *= ks
            H[0:2, si] = hr[0:2]
            hr[0:2] *= ks
        rr = clones.delta[row] - hr
        rr[2] = (rr[2] + math.pi) % (2.0 * math.pi) - math.pi
        r[q], Hx[q], Hc[q] = rr, H, hc
    return r, Hx, Hc, j0


def _smooth_clones(
    xs: F64,
    Rs: F64,
    es: F64,
    extra: F64,
    P_post: F64,
    P_prior: F64,
    Phi: F64,
    x_prior: F64,
    R_prior: F64,
    Ps: F64,
    clones: CloneHistory,
) -> None:
    """The clone-aware pass in place over ``xs``, ``Rs``, ``es``, ``Ps`` (the module docstring): the schedule and
    the relative motions' blocks here, the forward reconstruction and the backward pass compiled
    (``_kernel.clones_smooth``)."""
    from ._aot import kernels

    clones_smooth = kernels().clones_smooth

    S, n = Phi.shape[0], P_post.shape[1]
    h = clones
    ncl = h.created.size
    r, Hx, Hc, j0 = relative_blocks(h, xs[:, 0:3], Rs, x_prior, R_prior, extra)
    # the clone taken at each epoch, the clones alive at each epoch's end, the drops per epoch, the epochs whose
    # events change the clones' conditional (a snapshot of it is kept there), and each epoch's offsets (S + 2, 7)
    # into the flat records: M, ch, snapshot, drop regression F, J, Sig_D|R, ch_D
    ep_new = np.full(S + 1, -1, np.int64)
    ep_new[h.created] = np.arange(ncl)
    gone = h.dropped <= S
    step = np.zeros(S + 2, np.int64)
    np.add.at(step, h.created, 1)
    np.add.at(step, h.dropped[gone], -1)
    cnt = np.cumsum(step)[: S + 1]
    nd = np.bincount(h.dropped[gone], minlength=S + 1)[: S + 1].astype(np.int64)
    snap = nd > 0
    snap[h.rel_epoch] = True
    a3, p3, d3 = 3 * cnt, 3 * np.r_[0, cnt[:-1]], 3 * nd
    sizes = np.stack([a3 * n, a3, p3 * p3 * snap, d3 * (p3 - d3), d3 * n, d3 * d3, d3], axis=1)
    off = np.zeros((S + 2, 7), np.int64)
    off[1:] = np.cumsum(sizes, axis=0)
    bufs = [np.empty(int(off[S + 1, i])) for i in range(7)]
    c = lambda a: np.require(a, requirements=("C", "A", "W"))  # noqa: E731 (one numba signature)
    args = (xs, Rs, es, extra, P_post, P_prior, Phi, x_prior, R_prior, Ps, h.dropped, j0, h.rel_epoch, h.rel_clone)
    clones_smooth(*map(c, args), c(r), c(Hx), c(Hc), c(h.cov[h.rel_row]), c(ep_new), c(nd), c(snap), c(off), *bufs)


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
    clones: CloneHistory | None = None,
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
        Posterior and predicted covariances of the base state (``P_prior[0]`` unused).
    Phi : ndarray, shape (S, n, n)
        Segment transitions.
    x_prior : ndarray, shape (S + 1, 12)
        Predicted nominal (position, velocity, accelerometer bias, gyro bias).
    R_prior : ndarray, shape (S + 1, 3, 3)
        Predicted attitudes.
    clones : CloneHistory, optional
        The filter's clones and the relative motions it accepted; without it (or without clones) the base-state
        recursion.
    """
    from ._aot import kernels

    rts_loop = kernels().rts_loop

    xs = np.ascontiguousarray(np.concatenate([pos_n, vel_n, accel_bias, gyro_bias], axis=1))
    Rs = np.ascontiguousarray(R_nb).copy()
    es = np.ascontiguousarray(extra).copy()
    Ps = np.ascontiguousarray(P_post).copy()
    if clones is not None and clones.created.size:
        _smooth_clones(xs, Rs, es, np.ascontiguousarray(extra), P_post, P_prior, Phi, x_prior, R_prior, Ps, clones)
    else:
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
