"""The local control socket: what attached consoles read (``feed``) and the server (``server``)."""
