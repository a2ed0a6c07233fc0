"""Are the DVL scale factor and mounting yaw observable on this mission? Planted-error tests from the manoeuvres.

Without absolute position, the DVL scale is seen only through the accelerometers: a scale error makes the DVL's
velocity changes disagree with the integrated specific force, so it shows where the vehicle accelerates, turns or
changes speed, and a tactical IMU sees it better than a MEMS one. Rather than a closed-form Gramian of the full
error-state model, :func:`dvl_scale_observability` asks the filter itself: the DVL velocities are multiplied by
``1 + delta`` and by ``1 - delta`` (two planted scale errors, the same data otherwise), the filter is run with a
scale-factor state on each, and the share of the planted difference its estimates recover,
``gain = (s_plus - s_minus) / (2 delta)``, is the weight the data carry against the prior (1: the data decide,
0: the prior decides). The scale is called observable when ``gain >= 0.5``. :func:`dvl_yaw_observability` does the
same for the yaw of the DVL mounting (the misalignment state about z): the velocities are turned by ``+-delta``
about the instrument's z axis.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import EstimationError
from ..types import MissionBundle
from .config import FusionConfig
from .filter import run_filter

__all__ = ["ScaleObservability", "dvl_scale_observability", "dvl_yaw_observability"]


@dataclass(frozen=True)
class ScaleObservability:
    """Result of :func:`dvl_scale_observability` (or :func:`dvl_yaw_observability`, in rad).

    Attributes
    ----------
    gain : float
        Share of a planted DVL scale difference that the filter's scale estimate recovers (0 to about 1).
    observable : bool
        ``gain >= threshold``.
    delta : float
        Planted scale error (fraction), applied as ``1 + delta`` and ``1 - delta`` (yaw: rad).
    s_plus, s_minus : float
        Final estimates of the two runs (fraction; yaw: rad, in the sense of the planted turn).
    prior_sigma : float
        The state's prior one-sigma (``config.dvl_scale_sigma``, else 0.01; yaw: ``dvl_misalignment_sigma_deg`` in rad).
    """

    gain: float
    observable: bool
    delta: float
    s_plus: float
    s_minus: float
    prior_sigma: float

    def to_dict(self) -> dict[str, float | bool]:
        """JSON-ready form."""
        return dataclasses.asdict(self)


def dvl_scale_observability(
    bundle: MissionBundle,
    config: FusionConfig | None = None,
    *,
    delta: float = 0.02,
    threshold: float = 0.5,
) -> ScaleObservability:
    """Planted-scale observability test of the DVL scale factor on ``bundle`` (see the module docstring).

    Parameters
    ----------
    bundle : MissionBundle
        Needs ``imu`` and ``dvl``.
    config : FusionConfig, optional
        Filter settings; ``estimate_dvl_scale`` is switched on for the test.
    delta : float
        Planted scale error, fraction (default 2 %, twice the default prior sigma).
    threshold : float
        Smallest ``gain`` called observable.

    Returns
    -------
    ScaleObservability

    Raises
    ------
    EstimationError
        No DVL stream, or ``delta`` not in (0, 0.5).
    """
    if bundle.dvl is None or len(bundle.dvl) == 0:
        raise EstimationError("dvl_scale_observability: the bundle has no DVL stream")
    if not 0.0 < delta < 0.5:
        raise EstimationError(f"dvl_scale_observability: delta = {delta}, expected 0 < delta < 0.5")
    cfg = config or FusionConfig()
    # the prior must cover the planted +-delta: the configured one, else 0.01 (not a mission's declared scale sigma,
    # which may be far smaller than delta)
    cfg = cfg.model_copy(update={"estimate_dvl_scale": True, "dvl_scale_sigma": cfg.dvl_scale_sigma or 0.01})
    d = bundle.dvl
    est = []
    for sgn in (1.0, -1.0):
        planted = dataclasses.replace(d, vel_d=np.asarray(d.vel_d) * (1.0 + sgn * delta))
        r = run_filter(dataclasses.replace(bundle, dvl=planted), cfg)
        est.append(float(r.options["dvl_scale"][-1]))
    gain = (est[0] - est[1]) / (2.0 * delta)
    return ScaleObservability(gain, bool(gain >= threshold), delta, est[0], est[1], cfg.dvl_scale_sigma)


def dvl_yaw_observability(
    bundle: MissionBundle,
    config: FusionConfig | None = None,
    *,
    delta_deg: float = 2.0,
    threshold: float = 0.5,
) -> ScaleObservability:
    """Planted-yaw observability test of the DVL mounting yaw (the z misalignment state) on ``bundle``.

    The DVL velocities are turned by ``+delta`` and ``-delta`` about the instrument's z axis; turning the measured
    vector by ``+delta`` is a misalignment state of ``-delta``, so ``gain = -(m_plus - m_minus) / (2 delta)``.

    Parameters
    ----------
    bundle : MissionBundle
        Needs ``imu`` and ``dvl``.
    config : FusionConfig, optional
        Filter settings; ``estimate_dvl_misalignment`` is switched on for the test.
    delta_deg : float
        Planted yaw, deg (default 2, twice the default prior sigma).
    threshold : float
        Smallest ``gain`` called observable.

    Returns
    -------
    ScaleObservability
        With ``delta``, ``s_plus``, ``s_minus`` and ``prior_sigma`` in rad (``s_*`` in the planted turn's sense).

    Raises
    ------
    EstimationError
        No DVL stream, or ``delta_deg`` not in (0, 20).
    """
    if bundle.dvl is None or len(bundle.dvl) == 0:
        raise EstimationError("dvl_yaw_observability: the bundle has no DVL stream")
    if not 0.0 < delta_deg < 20.0:
        raise EstimationError(f"dvl_yaw_observability: delta_deg = {delta_deg}, expected 0 < delta_deg < 20")
    cfg = (config or FusionConfig()).model_copy(update={"estimate_dvl_misalignment": True})
    d, delta = bundle.dvl, float(np.radians(delta_deg))
    est = []
    for sgn in (1.0, -1.0):
        turned = Rotation.from_euler("z", sgn * delta).apply(np.array(d.vel_d))
        partial = ~np.asarray(d.valid)[:, :2].all(axis=1)  # a turn would mix a missing axis into the valid one
        turned[partial] = np.asarray(d.vel_d)[partial]
        r = run_filter(dataclasses.replace(bundle, dvl=dataclasses.replace(d, vel_d=turned)), cfg)
        est.append(-float(r.options["dvl_misalignment"][-1, 2]))
    gain = (est[0] - est[1]) / (2.0 * delta)
    prior = float(np.radians(cfg.dvl_misalignment_sigma_deg))
    return ScaleObservability(gain, bool(gain >= threshold), delta, est[0], est[1], prior)
