"""Correlation registration (paper eq. 6): planted polar and Cartesian shifts, peers, ambiguity, covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import fourier_shift, gaussian_filter

from auvnav.errors import DataError
from auvnav.sonar import SonarConfig, build_scans, correlate, register_polar, register_scans, register_translation
from auvnav.sonar.register import register_grids
from auvnav.sonar.scans import scan_cartesian
from auvnav.sonar.synthetic import pool_scene, render_pings, sweep_angles
from auvnav.types import SonarPings


def scene_image(rng, n=128, margin=24, blur=1.5):
    img = np.zeros((n, n))
    inner = rng.random((n - 2 * margin, n - 2 * margin)) ** 4
    img[margin:-margin, margin:-margin] = gaussian_filter(inner, blur)
    return img


@pytest.mark.parametrize("shift", [(5, -3), (0, 0), (-11, 7), (12, 12)])
def test_integer_cartesian_shift_recovered_exactly(shift):
    rng = np.random.default_rng(0)
    a = scene_image(rng)
    b = np.roll(a, shift, axis=(0, 1))  # content moves by +shift: a[x] == b[x + shift]
    est = register_translation(a, b, max_shift=16)
    assert est.ok, est.reason
    np.testing.assert_allclose(est.shift, shift, atol=1e-3)  # exact up to single-precision FFT rounding
    assert est.peak == pytest.approx(1.0, abs=1e-5)


def test_subpixel_shift_and_peers_agree():
    cv2 = pytest.importorskip("cv2")
    skreg = pytest.importorskip("skimage.registration")
    rng = np.random.default_rng(1)
    a = scene_image(rng, n=256, margin=40, blur=2.5)
    true = np.array([3.3, -6.6])
    b = np.real(np.fft.ifft2(fourier_shift(np.fft.fft2(a), true)))
    est = register_translation(a, b, max_shift=20)
    assert est.ok
    # a 3x3 Gaussian peak fit: within 0.08 cell of a Fourier (band-limited) sub-cell shift
    np.testing.assert_allclose(est.shift, true, atol=0.08)
    # skimage returns the shift that registers b onto a (= -content shift); upsampled DFT, near exact here
    sk, _, _ = skreg.phase_cross_correlation(a, b, upsample_factor=20)
    np.testing.assert_allclose(-sk, true, atol=0.05)
    # OpenCV returns (x = axis 1, y = axis 0) of the content shift; its 5x5 centroid is the coarsest of the three
    (cx, cy), _ = cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64))
    np.testing.assert_allclose([cy, cx], true, atol=0.4)


def test_correlation_matches_direct_sum_of_eq6():
    rng = np.random.default_rng(2)
    a = rng.random((9, 11))
    b = rng.random((9, 11))
    y = correlate(a, b, max_shift=(3, 4))
    norm = math.sqrt((a * a).sum() * (b * b).sum())
    for s0 in range(-3, 4):
        for s1 in range(-4, 5):
            direct = 0.0
            for i in range(9):
                for j in range(11):
                    if 0 <= i + s0 < 9 and 0 <= j + s1 < 11:
                        direct += a[i, j] * b[i + s0, j + s1]
            assert y[s0 + 3, s1 + 4] == pytest.approx(direct / norm, abs=1e-6)


def test_periodic_scene_is_rejected_as_ambiguous():
    a = np.zeros((96, 96))
    a[18:78:4, 18:78:4] = 1.0  # a 15 x 15 lattice of dots 4 cells apart: a lattice shift matches 14/15 as well
    a = gaussian_filter(a, 1.0)
    b = np.roll(a, (2, 1), axis=(0, 1))
    est = register_translation(a, b, max_shift=12, max_second_peak=0.9, min_psr=5.0)
    assert not est
    assert est.reason.startswith("ambiguous peak")
    empty = register_translation(np.zeros((32, 32)), np.zeros((32, 32)), max_shift=4)
    assert not empty and "no positive correlation" in empty.reason


def test_covariance_shrinks_with_less_noise():
    rng = np.random.default_rng(3)
    a = scene_image(rng)
    sig = []
    for noise in (0.3, 0.03):
        b = np.roll(a, (2, 3), axis=(0, 1)) + noise * a.std() * rng.standard_normal(a.shape)
        est = register_translation(a, np.clip(b, 0, None), max_shift=8)
        assert np.all(np.linalg.eigvalsh(est.cov) > 0)
        sig.append(math.sqrt(est.cov[0, 0]))
    assert sig[1] < sig[0]


def _sector_pings(bins_fn, rows, step, *, t0=0.0, nb=120, bin_size=0.1):
    ang = rows * step
    bins = np.array([bins_fn(r) for r in rows], dtype=np.float32)
    return SonarPings(t0 + 0.1 * np.arange(rows.size), ang, bins, np.full(rows.size, nb), 0.0, bin_size)


def test_planted_polar_shift_recovered_exactly():
    rng = np.random.default_rng(4)
    step = 2 * math.pi / 200
    nb = 120
    world = np.zeros((200, nb))  # intensity by (bearing row, range bin); content stays inside both scans
    world[30:85, 20:100] = gaussian_filter(rng.random((55, 80)) ** 6, 1.0) * 100
    rows = np.arange(20, 95)
    k_bear, k_rng = 3, -5  # content moves +3 bearing rows and -5 range bins from scan a to scan b
    pa = _sector_pings(lambda r: world[r], rows, step)
    pb = _sector_pings(lambda r: np.roll(world[(r - k_bear) % 200], k_rng), rows, step, t0=10.0)
    both = SonarPings(
        np.r_[pa.t, pb.t], np.r_[pa.angle, pb.angle], np.r_[pa.bins, pb.bins], np.r_[pa.n_bins, pb.n_bins], 0.0, 0.1
    )
    cfg = SonarConfig(method="polar", max_gap_s=1.0)
    scans = build_scans(both, cfg)
    assert len(scans) == 2
    m = register_polar(scans[0], scans[1], cfg)
    assert m.ok, m.reason
    np.testing.assert_allclose(m.polar_shift, [k_bear * step, k_rng * 0.1], atol=1e-6)
    assert m.delta_s[2] == pytest.approx(-k_bear * step)


def _two_static_scans(d_s, *, step=np.radians(1.8), seed=0):
    """Two 135 deg sector scans from head poses 0 and d_s (head frame at scan 1 = d_s in scan 0)."""
    scene = pool_scene(rng=seed)
    n = 76
    ang = sweep_angles(n, step=step, sector=np.radians(135), center=0.0)
    p0 = np.array([-4.0, 1.0, 0.2])
    c, s = math.cos(p0[2]), math.sin(p0[2])
    p1 = np.array([p0[0] + c * d_s[0] - s * d_s[1], p0[1] + s * d_s[0] + c * d_s[1], p0[2] + d_s[2]])
    kw = {"n_bins": 200, "bin_size": 0.1, "rng": seed, "speckle": False, "noise": 0.0}
    a = render_pings(np.arange(n) * 0.1, ang, (np.array([0.0]), p0[None]), scene, **kw)
    b = render_pings(20 + np.arange(n) * 0.1, ang[::-1], (np.array([0.0]), p1[None]), scene, **kw)
    both = SonarPings(np.r_[a.t, b.t], np.r_[a.angle, b.angle], np.r_[a.bins, b.bins], None, 0.0, 0.1)
    return both


@pytest.mark.parametrize("d_s", [(0.8, -0.3, math.radians(4.0)), (-0.5, 0.6, math.radians(-2.5)), (0.0, 0.0, 0.0)])
def test_planted_cartesian_motion_recovered(d_s):
    pings = _two_static_scans(d_s)
    cfg = SonarConfig(threshold_fraction=0.0, smooth_sigma_m=0.0, max_gap_s=5.0)
    scans = build_scans(pings, cfg)
    assert len(scans) == 2
    m = register_scans(scans[0], scans[1], cfg)
    assert m.ok, m.reason
    np.testing.assert_allclose(m.delta_s[:2], d_s[:2], atol=0.03)
    assert math.degrees(abs(m.delta_s[2] - d_s[2])) < 0.2
    sd = np.sqrt(np.diag(m.cov_s))
    assert np.all(sd > 0) and sd[0] < 0.2 and math.degrees(sd[2]) < 1.0


def test_cropping_to_the_content_keeps_eq6_exact():
    rng = np.random.default_rng(7)
    a = np.zeros((40, 36))
    b = np.zeros((40, 36))
    a[12:30, 5:20] = rng.random((18, 15))  # content away from the borders: correlate crops to the union box
    b[15:33, 8:22] = rng.random((18, 14))
    y = correlate(a, b, max_shift=(6, 5), center=(2, 1))
    norm = math.sqrt((a * a).sum() * (b * b).sum())
    for s0 in range(-4, 9):
        for s1 in range(-4, 7):
            direct = sum(
                a[i, j] * b[i + s0, j + s1]
                for i in range(40)
                for j in range(36)
                if 0 <= i + s0 < 40 and 0 <= j + s1 < 36
            )
            assert y[s0 - 2 + 6, s1 - 1 + 5] == pytest.approx(direct / norm, abs=1e-6)


@pytest.mark.parametrize("d_s", [(0.8, -0.3, math.radians(4.0)), (1.2, 0.2, math.radians(-7.0))])
def test_grid_registration_rotation_from_one_polar_correlation(d_s):
    """register_grids: rotation from the polar form, then one translation correlation on the de-rotated grid."""
    pings = _two_static_scans(d_s)
    cfg = SonarConfig(threshold_fraction=0.0, smooth_sigma_m=0.0, max_gap_s=5.0)
    scans = build_scans(pings, cfg)
    cell = 20.0 / 256
    a = scan_cartesian(scans[0], n=512, cell=cell, blur_cells=1.0)
    b = scan_cartesian(scans[1], n=512, cell=cell, blur_cells=1.0)
    # a prior as an INS gives it: translation to a few cm, rotation off by 1.5 deg
    prior = (d_s[0] / cell + 0.3, d_s[1] / cell - 0.3, d_s[2] + math.radians(1.5))
    m = register_grids(a, b, prior=prior)
    assert m.ok, m.reason
    np.testing.assert_allclose(m.delta[:2] * cell, d_s[:2], atol=0.04)
    assert math.degrees(abs(m.delta[2] - d_s[2])) < 0.25
    assert np.all(np.linalg.eigvalsh(m.cov) > 0)
    with pytest.raises(DataError, match=r"register_grids: grid shapes \(512, 512\) and \(4, 4\)"):
        register_grids(a, np.zeros((4, 4)))


def test_scene_alike_at_every_rotation_gives_translation_only_or_a_reason():
    """A head at the centre of a round tank: every rotation matches as well, so no rotation is claimed: the
    translation (sharp: the wall's range) is measured with the rotation held at the prior's (zero), declared
    unobserved with the variance of a rotation uniform over the search; or, as configured, the pair is rejected."""
    ang_w = np.linspace(0, 2 * np.pi, 1500, endpoint=False)
    scene = (np.column_stack([8.0 * np.cos(ang_w), 8.0 * np.sin(ang_w)]), np.ones(ang_w.size))
    step = np.radians(1.8)
    n = 400
    ang = sweep_angles(n, step=step)
    kw = {"n_bins": 200, "bin_size": 0.05, "rng": 0, "speckle": False, "noise": 0.0}
    p = render_pings(np.arange(n) * 0.1, ang, (np.array([0.0]), np.zeros((1, 3))), scene, **kw)
    cfg = SonarConfig(max_gap_s=5.0)
    scans = build_scans(p, cfg)
    assert len(scans) == 2 and scans[0].kind == "full"
    m = register_scans(scans[0], scans[1], cfg)
    assert m, m.reason
    assert not m.rotation_observed
    np.testing.assert_allclose(m.delta_s, 0.0, atol=0.01)  # static head, rotation held at zero
    assert m.cov_s[2, 2] == pytest.approx(math.radians(10.0) ** 2 / 3.0)  # uniform over +-10 deg, no floor added
    assert np.sqrt(np.diag(m.cov_s)[:2]).max() < 0.1  # the translation itself is well determined
    assert np.all(np.linalg.eigvalsh(m.cov_s) > 0)
    rej = register_scans(scans[0], scans[1], cfg.model_copy(update={"ambiguous_rotation": "reject"}))
    assert not rej
    assert rej.reason.startswith("ambiguous rotation: the best rotation scores")
    assert "(limit 10 %)" in rej.reason
    strict = register_scans(scans[0], scans[1], cfg.model_copy(update={"unobserved_min_psr": 1e6}))
    assert not strict
    assert "needed when the rotation is not observed" in strict.reason
    # with a trajectory (the polar rotation step) the rotation is held at the trajectory's: a turn of 2 deg over
    # 51 s, interpolated between the scans' mid-times 20 s apart
    from scipy.spatial.transform import Rotation

    from auvnav.types import Trajectory

    att = Rotation.from_euler("ZYX", [[0.0, 0.0, 0.0], [math.radians(2.0), 0.0, 0.0]])
    traj = Trajectory(np.array([-1.0, 50.0]), np.zeros((2, 3)), att=att, name="turning")
    mt = register_scans(scans[0], scans[1], cfg, trajectory=traj)
    assert mt, mt.reason
    assert not mt.rotation_observed
    prior_yaw = math.radians(2.0) * (scans[1].t_mid - scans[0].t_mid) / 51.0
    assert mt.delta_s[2] == pytest.approx(prior_yaw, abs=1e-9)
    np.testing.assert_allclose(mt.delta_s[:2], 0.0, atol=0.01)
    assert mt.cov_s[2, 2] == pytest.approx(math.radians(10.0) ** 2 / 3.0)


def test_masked_correlation_matches_its_direct_formula():
    """footprint="masked": y[s] / sqrt(sum a^2 M_b(x+s) * sum M_a b(x+s)^2), overlap energies held >= 20 %."""
    rng = np.random.default_rng(8)
    ma = np.zeros((20, 22))
    mb = np.zeros((20, 22))
    ma[3:17, 2:15] = 1.0
    mb[5:19, 6:20] = 1.0
    a = rng.random((20, 22)) * ma
    b = rng.random((20, 22)) * mb
    y = correlate(a, b, max_shift=(3, 4), mask_a=ma, mask_b=mb, mask_factor=1)
    aa, bb = (a * a).sum(), (b * b).sum()
    for s0 in range(-3, 4):
        for s1 in range(-4, 5):
            num = ea = eb = 0.0
            for i in range(20):
                for j in range(22):
                    if 0 <= i + s0 < 20 and 0 <= j + s1 < 22:
                        num += a[i, j] * b[i + s0, j + s1]
                        ea += a[i, j] ** 2 * mb[i + s0, j + s1]
                        eb += ma[i, j] * b[i + s0, j + s1] ** 2
            want = num / math.sqrt(max(ea, 0.2 * aa) * max(eb, 0.2 * bb))
            assert y[s0 + 3, s1 + 4] == pytest.approx(want, rel=1e-5)


@pytest.mark.parametrize(("center", "periodic"), [((0, 0), False), ((5, -4), False), ((-7, 9), True), ((3, 2), True)])
def test_shift_window_by_offset_placement_matches_direct_sum(center, periodic):
    """The fast path of register_grids (b placed at max_shift - center, partial inverse DFT) is eq. 6 exactly:
    linear on padded axes, periodic along axis 0 when its length is the image's."""
    from auvnav.sonar.register import _fft_len, _spectrum, _xcorr_window

    rng = np.random.default_rng(7)
    h, w, m = 13, 10, (3, 2)
    a = rng.random((h, w)).astype(np.float32)
    b = rng.random((h, w)).astype(np.float32)
    shape = (h if periodic else _fft_len(h, m[0] + abs(center[0]), False), _fft_len(w, m[1] + abs(center[1]), False))
    fa, aa = _spectrum("test_a", a, shape)
    y, bb = _xcorr_window(fa, b, shape, m, center)
    assert y.shape == (2 * m[0] + 1, 2 * m[1] + 1)
    assert aa == pytest.approx(float((a.astype(np.float64) ** 2).sum()), rel=1e-5)
    assert bb == pytest.approx(float((b.astype(np.float64) ** 2).sum()), rel=1e-5)
    for k0 in range(y.shape[0]):
        for k1 in range(y.shape[1]):
            s0, s1 = center[0] + k0 - m[0], center[1] + k1 - m[1]
            direct = 0.0
            for i in range(h):
                for j in range(w):
                    ib = (i + s0) % h if periodic else i + s0
                    if 0 <= ib < h and 0 <= j + s1 < w:
                        direct += float(a[i, j]) * float(b[ib, j + s1])
            assert y[k0, k1] == pytest.approx(direct, abs=1e-4)


@pytest.mark.parametrize(
    ("center", "circular"), [((0, 0), False), ((5, -4), False), ((-6, 3), False), ((-7, 9), True), ((3, 2), True)]
)
def test_correlate_window_by_offset_placement_is_eq6(center, circular):
    """correlate's OpenCV path (b placed at max_shift - center, the inverse DFT of the window's rows only, the
    forward DFTs skipping zero rows; ninth session) is eq. 6 over the window: linear on padded axes (negative
    centres wrap the placement), periodic along axis 0 when asked."""
    rng = np.random.default_rng(17)
    h, w, m = 14, 11, (4, 3)
    a = rng.random((h, w))
    b = rng.random((h, w))
    y = correlate(a, b, max_shift=m, center=center, circular=(circular, False))
    assert y.shape == (2 * m[0] + 1, 2 * m[1] + 1)
    norm = math.sqrt((a * a).sum() * (b * b).sum())
    for k0 in range(y.shape[0]):
        for k1 in range(y.shape[1]):
            s0, s1 = center[0] + k0 - m[0], center[1] + k1 - m[1]
            direct = 0.0
            for i in range(h):
                for j in range(w):
                    ib = (i + s0) % h if circular else i + s0
                    if 0 <= ib < h and 0 <= j + s1 < w:
                        direct += a[i, j] * b[ib, j + s1]
            assert y[k0, k1] == pytest.approx(direct / norm, abs=1e-6)


def test_grid_registration_is_thread_safe():
    """register_grids keeps its scratch buffers per thread: two threads registering different pairs at once get
    exactly the results of one thread doing them in turn."""
    from concurrent.futures import ThreadPoolExecutor

    cell = 20.0 / 256
    jobs = []
    for d_s in ((0.8, -0.3, math.radians(4.0)), (1.2, 0.2, math.radians(-7.0))):
        scans = build_scans(
            _two_static_scans(d_s), SonarConfig(threshold_fraction=0.0, smooth_sigma_m=0.0, max_gap_s=5.0)
        )
        ga = scan_cartesian(scans[0], n=512, cell=cell, blur_cells=1.0)
        gb = scan_cartesian(scans[1], n=512, cell=cell, blur_cells=1.0)
        jobs.append((ga, gb, (d_s[0] / cell, d_s[1] / cell, d_s[2])))
    seq = [register_grids(a, b, prior=p).delta for a, b, p in jobs]
    with ThreadPoolExecutor(max_workers=2) as pool:
        for _ in range(10):
            futs = [pool.submit(lambda j=j: register_grids(j[0], j[1], prior=j[2]).delta) for j in jobs]
            for f, ref in zip(futs, seq, strict=True):
                np.testing.assert_array_equal(f.result(), ref)


@pytest.mark.parametrize("periodic", [False, True])
def test_direct_shift_window_is_eq6(periodic):
    """_kernels.shift_window (the coarse-to-fine climb's full-resolution windows) is the direct sum of eq. 6:
    linear, or periodic along axis 0."""
    from auvnav.sonar._kernels import shift_window

    rng = np.random.default_rng(8)
    h, w = 12, 9
    a = rng.random((h, w)).astype(np.float32)
    b = rng.random((h, w)).astype(np.float32)
    for s0, s1 in ((0, 0), (3, -2), (-4, 5), (11, -8)):
        y = shift_window(a, b, s0, s1, 2, periodic)
        for k0 in range(5):
            for k1 in range(5):
                t0, t1 = s0 + k0 - 2, s1 + k1 - 2
                direct = 0.0
                for i in range(h):
                    ib = (i + t0) % h if periodic else i + t0
                    for j in range(w):
                        if 0 <= ib < h and 0 <= j + t1 < w:
                            direct += float(a[i, j]) * float(b[ib, j + t1])
                assert y[k0, k1] == pytest.approx(direct, rel=1e-5, abs=1e-5)


@pytest.mark.parametrize(
    ("shift", "center", "circular"),
    [
        ((5.4, -3.7), (0, 0), (False, False)),
        ((-13.2, 9.6), (-10, 8), (False, False)),
        ((7.3, 2.2), (0, 0), (True, False)),
    ],
)
def test_coarse_to_fine_peak_is_the_full_windows(shift, center, circular):
    """correlate_peak (decimated window, then the full-resolution climb) gives find_peak's estimate on the full
    correlation: the same sub-cell shift, correlation and covariance, to float32 FFT rounding."""
    from auvnav.sonar.correlation import correlate_peak, find_peak

    rng = np.random.default_rng(9)
    a = scene_image(rng, n=160, margin=30, blur=1.5)
    if circular[0]:
        a = gaussian_filter(rng.random((160, 100)) ** 4, 1.5, mode=("wrap", "constant"))
        a[:, :20] = a[:, -20:] = 0.0
    b = np.real(np.fft.ifft2(fourier_shift(np.fft.fft2(a), shift)))
    if not circular[0]:
        b[b < 0] = 0.0
    kw = {"max_shift": (20, 20), "center": center, "circular": circular}
    full = find_peak(correlate(a, b, **kw), max_shift=(20, 20), center=center, n_support=5000)
    est, y = correlate_peak(a, b, decimation=2, n_support=5000, **kw)
    assert y.shape == (21, 21)  # the decimated window served
    assert est.ok and full.ok
    np.testing.assert_allclose(est.shift, full.shift, atol=1e-4)
    np.testing.assert_allclose(est.shift, shift, atol=0.1)
    assert est.peak == pytest.approx(full.peak, rel=1e-5)
    np.testing.assert_allclose(est.cov, full.cov, rtol=1e-3)
    assert est.info_scale == pytest.approx(full.info_scale, rel=1e-3)
    # decimation 1: the full correlation itself
    one, y1 = correlate_peak(a, b, decimation=1, n_support=5000, **kw)
    assert y1.shape == (41, 41)
    np.testing.assert_array_equal(one.shift, full.shift)


def test_coarse_window_given_replaces_the_decimated_correlation():
    """A coarse window formed elsewhere (here the correlation of the same scene binned on a twice coarser grid,
    not the decimated images') starts the same full-resolution climb: the same estimate bit for bit as the
    decimated window's, while its peak-to-sidelobe ratio is the given window's. The decimated window itself given
    as ``coarse`` reproduces the default call exactly; a window of another shape is ignored."""
    from auvnav.sonar.correlation import _decimate, correlate_peak

    rng = np.random.default_rng(11)
    a = scene_image(rng, n=160, margin=30, blur=1.5)
    b = np.real(np.fft.ifft2(fourier_shift(np.fft.fft2(a), (5.4, -3.7))))
    b[b < 0] = 0.0
    kw = {"max_shift": (20, 20), "decimation": 2, "n_support": 5000}
    est, y = correlate_peak(a, b, **kw)
    same, y_same = correlate_peak(a, b, coarse=y.copy(), **kw)
    np.testing.assert_array_equal(y_same, y)
    np.testing.assert_array_equal(same.shift, est.shift)
    np.testing.assert_array_equal(same.cov, est.cov)
    assert (same.peak, same.psr, same.second_peak) == (est.peak, est.psr, est.second_peak)
    # another coarse form of the same scene: 4 x 4 block sums correlated, then every other shift dropped
    a4 = _decimate(np.asarray(a, np.float32), 4)
    b4 = _decimate(np.asarray(b, np.float32), 4)
    y4 = correlate(np.kron(a4, np.ones((2, 2))), np.kron(b4, np.ones((2, 2))), max_shift=(10, 10))
    other, y_other = correlate_peak(a, b, coarse=y4, **kw)
    assert y_other.shape == (21, 21) and not np.array_equal(y_other, y)
    np.testing.assert_array_equal(other.shift, est.shift)
    np.testing.assert_array_equal(other.cov, est.cov)
    assert other.peak == est.peak and other.psr != est.psr
    ignored, _ = correlate_peak(a, b, coarse=np.zeros((5, 5)), **kw)
    np.testing.assert_array_equal(ignored.shift, est.shift)
    assert ignored.psr == est.psr


def test_coarse_to_fine_judges_close_calls_on_the_full_window():
    """A peak-to-sidelobe ratio near a gate in the decimated window is decided on the full window: the estimate
    and its quality figures are then find_peak's exactly."""
    from auvnav.sonar.correlation import correlate_peak, find_peak

    rng = np.random.default_rng(10)
    a = scene_image(rng, n=128, margin=24, blur=1.0)
    b = np.roll(a, (4, -6), axis=(0, 1)) + 0.8 * gaussian_filter(rng.random((128, 128)), 1.0)
    kw = {"max_shift": (16, 16)}
    full = find_peak(correlate(a, b, **kw), min_psr=1e3, **kw)
    est, y = correlate_peak(a, b, min_psr=1e3, **kw)  # every ratio is a close call at this gate
    assert y.shape == (33, 33)
    assert not est.ok and est.reason == full.reason
    np.testing.assert_array_equal(est.shift, full.shift)
    assert est.psr == full.psr


def test_rotation_contrast_is_the_numpy_median_form():
    """_rotation_contrast's partition median against ``1 - np.median / max`` bit for bit: odd and even counts, ties,
    plateaus, a single score; 0 for no score, all-zero scores and a NaN score."""
    from auvnav.sonar.correlation import _rotation_contrast

    rng = np.random.default_rng(21)
    for n in (1, 2, 3, 4, 5, 61, 199, 200, 201):
        for t in range(60):
            sc = rng.random(n) * rng.uniform(0.1, 2.0)
            if t % 3 == 0:
                sc[rng.integers(n)] = sc.max()
            if t % 5 == 0:
                sc[: n // 2] = sc[0]
            assert _rotation_contrast(sc) == 1.0 - float(np.median(sc)) / float(sc.max())
    assert _rotation_contrast(np.zeros(0)) == 0.0
    assert _rotation_contrast(np.zeros(4)) == 0.0
    assert _rotation_contrast(np.array([np.nan, 1.0, 0.5])) == 0.0


def test_polar_coords_moved_is_the_numpy_form_bit_for_bit():
    """polar_coords moves float64 points by the compiled pass (_kernels.move_points): the same bearings, bit for
    bit, as the numpy expression it replaced, and ranges sqrt(x^2 + y^2) (_kernels.point_ranges) bit for bit as
    numpy's and within 2 ulp of np.hypot (which served before the ninth session), for contiguous and strided
    points, numpy-scalar motions and no points; float32 points (a prepared pair's with a prior) take the same
    passes: moved in float64 and rounded to float32, their bearings numpy's float32 arctan2, their ranges the
    float32 sqrt(x^2 + y^2)."""
    from auvnav.sonar.correlation import polar_coords

    rng = np.random.default_rng(23)
    for n in (0, 1, 7, 31000):
        x, y = rng.normal(0.0, 5.0, n), rng.normal(0.0, 5.0, n)
        m = (float(rng.normal()), float(rng.normal()), float(rng.normal()))
        c, s = math.cos(m[2]), math.sin(m[2])
        xr, yr = c * x - s * y + m[0], s * x + c * y + m[1]
        want = (np.arctan2(yr, xr), np.sqrt(xr * xr + yr * yr))
        for got in (polar_coords(x, y, m), polar_coords(*np.stack([x, y], 1).T, tuple(np.float64(v) for v in m))):
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])
            np.testing.assert_array_max_ulp(got[1], np.hypot(xr, yr), maxulp=2)
        np.testing.assert_array_equal(polar_coords(x, y)[1], np.sqrt(x * x + y * y))
    x32, y32 = x.astype(np.float32), y.astype(np.float32)
    phi, r = polar_coords(x32, y32, m)
    assert phi.dtype == r.dtype == np.float32
    x64, y64 = x32.astype(np.float64), y32.astype(np.float64)
    xr, yr = (c * x64 - s * y64 + m[0]).astype(np.float32), (s * x64 + c * y64 + m[1]).astype(np.float32)
    np.testing.assert_array_equal(phi, np.arctan2(yr, xr))
    np.testing.assert_array_equal(r, np.sqrt(xr * xr + yr * yr))
    np.testing.assert_array_max_ulp(r, np.hypot(xr, yr), maxulp=2)
