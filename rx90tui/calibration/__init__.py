"""The offline calibration: registering a tracker to the robot from a recorded session
(:mod:`~rx90tui.calibration.registration`, the geometry; :mod:`~rx90tui.calibration.session`,
the session's still instants) and writing the result as ``[teleop.calibration.<site>]``
(:mod:`~rx90tui.calibration.config_file`). Used by ``rx90tui calibrate`` and the console;
the daemon never imports it (it reads the configuration, it does not rewrite it)."""
