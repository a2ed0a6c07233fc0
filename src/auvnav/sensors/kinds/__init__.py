"""The sensor kinds' declarations, one module each, and their registration (the one list of sensors).

Each module declares a ``KIND`` (:class:`auvnav.sensors.registry.SensorKind`) as plain data and imports no
compiled code, so reading the registry (bundle I/O, the CLI's help) stays light. The tuple below registers them,
in the order of ``--sensors`` help and of diagnostics; a new kind is a module here and one line in it.
"""

from __future__ import annotations

from ..registry import register, register_stream
from . import altimeter, attitude, camera, depth, dvl, heading, imu, position, sonar, trajectories

__all__ = ["altimeter", "attitude", "camera", "depth", "dvl", "heading", "imu", "position", "sonar", "trajectories"]

for _kind in (
    imu.KIND,
    dvl.KIND,
    depth.KIND,
    heading.KIND,
    attitude.KIND,
    position.KIND,
    altimeter.KIND,
    sonar.KIND,
    camera.KIND,
):
    register(_kind)
for _stream in (trajectories.TRUTH, trajectories.REFERENCE):
    register_stream(_stream)
