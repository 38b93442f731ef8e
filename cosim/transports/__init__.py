"""The buses between processes, one folder a transport, each with a python-can interface in
the shape of `cosim.localbus` (the in-process bus, which stays with the kernel):

- `cosim.transports.lockstep`: the kernel's own lockstep over UDP multicast, one process a
  node, the frames inside its datagrams (``udp_multicast``) or on SocketCAN (``socketcan``);
  python-can interface ``rbs_lockstep``.
- `cosim.transports.silkit`: Vector SIL Kit, one participant a group of nodes in SIL Kit's
  virtual time, the frames on a SIL Kit CAN network (``silkit``); python-can interface
  ``silkit``.

Both schedulers end their node processes through `cosim.transports.children`: one grace
period shared by all of them, then SIGTERM, or SIGKILL for a process still starting up.
"""
