"""How full the UDP sockets of a run's processes got, and what the kernel dropped.

Over UDP (the runners' default transport) a sample is lost on one host only when a socket's
receive queue overflows: the reader's receive thread did not get the CPU for long enough.
The kernel counts such drops per socket (``/proc/<pid>/net/udp``, last column; ``rx_queue``:
the bytes queued). :class:`UdpWatch` reads both for the sockets each process holds (its
``/proc/<pid>/fd``), whenever :meth:`track` is called (the runners: every second of the run
and before stopping the processes), so ``run.json`` says which process's socket lost
samples (``udp_sockets``) next to the loss the summaries count. Linux only; elsewhere it
reports nothing.
"""

from __future__ import annotations

import os

__all__ = ["UdpWatch"]


def _sockets(pid: int) -> set[str]:
    """Socket inodes the process holds open."""
    found = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return found
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            found.add(target[8:-1])
    return found


def _udp_table(pid: int) -> dict[str, tuple[int, int, int]]:
    """inode → (local port, rx_queue bytes, drops) of the UDP sockets in the process's
    network namespace."""
    rows = {}
    try:
        with open(f"/proc/{pid}/net/udp", encoding="ascii") as fh:
            lines = fh.read().splitlines()[1:]
    except OSError:
        return rows
    for line in lines:
        f = line.split()
        try:
            rows[f[9]] = (int(f[1].split(":")[1], 16), int(f[4].split(":")[1], 16), int(f[-1]))
        except (IndexError, ValueError):
            continue
    return rows


class UdpWatch:
    """Peak receive queue and drops of every UDP socket of some named processes."""

    def __init__(self) -> None:
        #: (process name, inode) -> [port, peak rx_queue bytes, drops]
        self.sockets: dict[tuple[str, str], list[int]] = {}

    def track(self, pids: dict[str, int]) -> None:
        """Read the UDP sockets of ``{name: pid}`` now (dead processes are skipped)."""
        for name, pid in pids.items():
            inodes = _sockets(pid)
            if not inodes:
                continue
            table = _udp_table(pid)
            for inode in inodes & table.keys():
                port, queued, drops = table[inode]
                seen = self.sockets.setdefault((name, inode), [port, 0, 0])
                seen[1] = max(seen[1], queued)
                seen[2] = max(seen[2], drops)

    def report(self) -> dict:
        """``{name: {"drops": n, "rx_queue_peak_bytes": b, "sockets": k}}`` per process."""
        out: dict[str, dict] = {}
        for (name, _inode), (_port, peak, drops) in sorted(self.sockets.items()):
            r = out.setdefault(name, {"drops": 0, "rx_queue_peak_bytes": 0, "sockets": 0})
            r["drops"] += drops
            r["rx_queue_peak_bytes"] = max(r["rx_queue_peak_bytes"], peak)
            r["sockets"] += 1
        return out
