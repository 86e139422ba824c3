"""Master-site drivers: programs that read a tracker and serve its poses as a P1 site.

Each driver runs on the machine the device is plugged into (as the original's ``OptoSocket``,
``Souris`` and Flock of Birds servers did) and streams ``time x y z phi theta psi`` lines to
any number of clients through :class:`~rx90tui.drivers.stream.P1Stream`.
"""
