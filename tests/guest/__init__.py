"""The test guest: a QEMU guest with SocketCAN that runs the tests marked ``vcan`` (boot.py
boots it, plugin.py is the pytest side, ``run`` the command line, ``init`` its PID 1)."""
