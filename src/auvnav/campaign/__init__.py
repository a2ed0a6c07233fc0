"""Many missions at once (layer above :mod:`auvnav.report`): survey campaigns and Monte-Carlo studies.

Each mission is one task on an executor (:mod:`auvnav.executor`): the local machine's processes by default, or
a Dask cluster (``scheduler="tcp://HOST:8786"``). A task reads its bundle from a path every worker can see and
writes its run folder atomically, so a worker that dies leaves nothing half-written and the scheduler reruns the
task elsewhere.

``run_batch(bundles, out, *, config=None, scheduler=None, workers=0, progress=None) -> Campaign``
    ``auvnav batch``: one run folder per mission under ``out/missions/``, the campaign table
    ``out/campaign.csv`` (the mission's duration, the distance the drift divides by (the reference's path length,
    else the fused track's; ``distance_source`` names which), ATE against the reference where one exists, drift,
    gating counts, wall and CPU time per mission; columns in :class:`MissionRow`) and ``out/campaign.html``. A
    failing mission is reported in its row and the others go on; a rerun skips the missions already complete
    (resumable); their rows saved by an older auvnav (``duration_s`` was the fused track's span, ``distance_m``
    the fused track's path length) are rewritten from the bundle and the mission's ``metrics.json``
    (``batch.ROW_VERSION``).
``run_montecarlo(runs, out, *, scenario="pool", seeds=None, duration_s=None, config=None, sensors=None, ...)``
    ``auvnav montecarlo``: simulate and run one mission per seed; NEES consistency over the runs (the share of
    epochs whose run-averaged NEES lies inside the two-sided 95 % chi-square bounds, per state), ATE and drift
    distributions, NIS per sensor, with figures. ``start="perturbed"`` starts each run's filter from the truth plus
    a draw of its initial covariance (``montecarlo.perturbed_start``); ``benchmarks/bench_fusion.py --consistency``
    is two such studies.
"""

from __future__ import annotations

from .batch import Campaign, MissionRow, run_batch
from .montecarlo import MonteCarlo, run_montecarlo

__all__ = ["Campaign", "MissionRow", "MonteCarlo", "run_batch", "run_montecarlo"]
