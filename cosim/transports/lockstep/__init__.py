"""The kernel's multi-process lockstep (``udp_multicast``, ``socketcan``): its datagrams
(`wire`) on a channel of two UDP multicast ports (`channel`), a node's and the scheduler's
ends of it (`peer`), how the frames travel (`carriers`: inside the datagrams, or on a CAN bus
of their own), the scheduler (`scheduler`), a node's process (`node_process`), the copy for
python-can's tools (`mirror`), passive readers of a run (`follower`, and `lockbus`, the run as
the python-can interface ``rbs_lockstep``)."""
