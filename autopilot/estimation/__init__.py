"""The parts of the state estimator behind ``autopilot.estimator.Estimator``.

* ``params``: :class:`EstimatorParams`, every gain, noise, gate and threshold;
* ``records``: the outputs (:class:`EstimatorState`, :class:`EstimatorHealth`) and the
  named records the parts pass each other (a buffered IMU frame, a GPS fix, the GPS
  tilt window);
* ``alignment``: the static window that gives the initial attitude and gyro bias;
* ``attitude_filter``: the multiplicative EKF on [δθ_ned, δb_g, δb_a];
* ``navigation``: the delayed-horizon NED Kalman filter, its now-predictor and the
  GPS, barometer and zero-velocity fusion;
* ``health``: the bookkeeping of rejected inputs, gates and test ratios, and the
  health report.

Imports go one way: ``health`` and ``records`` import nothing of the others,
``attitude_filter`` uses them, ``navigation`` also drives the attitude filter (the
GPS tilt measurement), and ``autopilot.estimator`` composes them all.
"""
