"""The robot backends: the simulated arm (:mod:`~rx90tui.robots.sim`, the embedded default),
the Stäubli V+ serial terminal (:mod:`~rx90tui.robots.vplus`) and a real-time controller's
setpoint stream over TCP (:mod:`~rx90tui.robots.stream`), the real ones behind
:mod:`~rx90tui.robots.limits`; their errors in :mod:`~rx90tui.robots.errors`. Each implements
:class:`rx90tui.arm.robot.Robot`; the pure wire parsing lives beside it
(:mod:`~rx90tui.robots.vplus_protocol`) and the serial I/O in
:mod:`~rx90tui.robots.vplus_link`."""
