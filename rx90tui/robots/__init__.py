"""Robot backends other than the simulated arm (:mod:`rx90tui.arm.sim_arm`): the Stäubli V+
serial terminal (:mod:`~rx90tui.robots.vplus`) and a real-time controller's setpoint stream
over TCP (:mod:`~rx90tui.robots.stream`), both behind :mod:`~rx90tui.robots.limits`. Each implements
:class:`rx90tui.arm.robot.Robot`; the pure wire parsing lives beside it
(:mod:`~rx90tui.robots.vplus_protocol`) and the serial I/O in
:mod:`~rx90tui.robots.vplus_link`."""
