"""auvnav: terrain-aided navigation for autonomous underwater vehicles.

auvnav estimates where an AUV is, and maps what it sees, from its own sensors: an inertial unit aided by a
Doppler velocity log, compass/AHRS, depth and altimeter, corrected by a mechanically scanned imaging sonar and a
monocular camera (the system of Sections II-IV of the paper in ``shared/paper``, and beyond it).

Conventions (stated once, used everywhere)
------------------------------------------
Frames, one letter each:

====  ==========================================================================
``n``  local navigation frame, North-East-Down (NED), origin at the mission origin
``b``  vehicle body frame, Forward-Right-Down (FRD), origin at the IMU
``d``  DVL instrument frame
``c``  camera frame (OpenCV: x right, y down, z along the optical axis)
``s``  sonar head frame (x along the head's zero angle, z down; head angle about +z)
====  ==========================================================================

* A vector names its frame as a suffix: ``vel_n``, ``omega_b``, ``accel_b``.
* ``R_ab`` maps vectors in frame ``b`` into frame ``a``: ``v_a = R_ab @ v_b``. ``R_nb`` is the attitude.
  Attitudes are :class:`scipy.spatial.transform.Rotation` objects; Euler angles are roll, pitch, yaw about
  x, y, z applied in the order yaw-pitch-roll (ZYX intrinsic, aerospace), ``R_nb = Rz(yaw) Ry(pitch) Rx(roll)``.
  Raw quaternions spell their order in the name (``quat_xyzw``).
* Lever arms ``r_bs_b``: position of sensor ``s`` relative to the body origin, expressed in ``b``.
* A homography ``H_21`` maps image-1 pixels into image 2.

Units: SI and radians everywhere inside the library; degrees appear only at file, CLI and plot boundaries and
are then named ``*_deg``. Noise densities are root-PSD (e.g. rad/s/sqrt(Hz)), with units in each docstring.

Shapes: stacks are ``(N, 3)`` and ``(N, 3, 3)``; pixel coordinates are ``(N, 2)`` as (x = column, y = row),
always; images are ``(H, W)`` or ``(H, W, 3)``.

Time: float64 seconds on one vehicle clock, strictly increasing within a stream (checked when data is built).
Sensors are associated by tolerance or interpolation, never by float equality; outputs at extra times are
interpolated and never change the estimate.

Errors: every failure the library anticipates raises a subclass of :class:`auvnav.errors.AuvnavError` with a
one-line message naming the file, line or field and what was expected. Library code never prints or exits.
"""

__version__ = "0.1.0"
