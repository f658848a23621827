"""``udpstats.UdpWatch``: the runners' view of their processes' UDP receive queues and the
datagrams the kernel dropped when one overflowed (issue 18: UDP loss on one host is a
receive thread that did not get the CPU, and run.json names the process)."""

from __future__ import annotations

import os
import socket

from tcopc_ros.ros.udpstats import UdpWatch


def test_an_overflowing_socket_is_counted_for_its_process():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)   # the kernel's minimum
        rx.bind(("127.0.0.1", 0))
        watch = UdpWatch()
        watch.track({"me": os.getpid()})
        before = watch.report()["me"]["drops"]
        for _ in range(200):                                         # nobody reads
            tx.sendto(b"x" * 100, rx.getsockname())
        watch.track({"me": os.getpid(), "gone": 2 ** 22 + 7})        # no such process
        report = watch.report()
        assert set(report) == {"me"}
        assert report["me"]["drops"] > before and report["me"]["rx_queue_peak_bytes"] > 0
        assert report["me"]["sockets"] >= 1
    finally:
        rx.close()
        tx.close()
