"""Fast DDS shared-memory files of a run's processes, and their removal after the processes die.

Every Fast DDS participant on one host creates files in ``/dev/shm``: its segments
(``fastrtps_<id>``; two per process here, one for our transport profile and one that
rmw_fastrtps adds for ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), its listening ports
(``fastrtps_port<N>`` and ``sem.fastrtps_port<N>_mutex``), each with a lock file
``<name>_el`` that the owner keeps ``flock``-ed while it lives. A participant that is shut
down removes its files; one that is killed (SIGKILL, a crash) leaves them behind — 777
such files were once found here after many fault tests, and a restarted process that met a
stale port of its predecessor once received nothing for minutes.

:class:`ShmTracker` learns which files each of a run's processes owns (the ``_el`` files it
holds open, from ``/proc/<pid>/fd``) while they run, and :meth:`~ShmTracker.cleanup` removes
those of them whose lock nobody holds any more — so nothing another process owns, and
nothing this run did not create, is ever touched.
"""

from __future__ import annotations

import fcntl
import os
import random
import re
from pathlib import Path

__all__ = ["SHM_DIR", "owned_files", "mapped_ports", "lock_is_free", "ShmTracker",
           "restart_profile"]

SHM_DIR = Path("/dev/shm")
_LOCK_SUFFIX = "_el"


def owned_files(pid: int) -> set[str]:
    """Base names of the Fast DDS files a live process owns (it holds their ``_el`` open)."""
    out: set[str] = set()
    fd_dir = f"/proc/{pid}/fd"
    try:
        fds = os.listdir(fd_dir)
    except OSError:
        return out
    for fd in fds:
        try:
            target = os.readlink(f"{fd_dir}/{fd}")
        except OSError:
            continue
        if target.startswith(str(SHM_DIR) + "/fastrtps_") and target.endswith(_LOCK_SUFFIX):
            out.add(Path(target).name[:-len(_LOCK_SUFFIX)])
    return out


def mapped_ports(pid: int) -> set[str]:
    """Names of the Fast DDS port segments a live process has mapped (``/proc/<pid>/maps``).

    A writer maps the ports of the listeners it sends to; when a listener is gone, Fast DDS
    can create the port again from the writer's side: a port segment without lock file.
    """
    out: set[str] = set()
    prefix = str(SHM_DIR) + "/fastrtps_port"
    try:
        with open(f"/proc/{pid}/maps", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                at = line.find(prefix)
                if at >= 0 and not line.rstrip().endswith("(deleted)"):
                    out.add(Path(line[at:].strip()).name)
    except OSError:
        pass
    return out


def _mapped_by_anyone() -> set[str]:
    """Port segments mapped by any live process now."""
    out: set[str] = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            out |= mapped_ports(int(entry))
    return out


def lock_is_free(base: str) -> bool:
    """True when no process holds the lock file of ``base`` (its owner is gone)."""
    try:
        fd = os.open(SHM_DIR / (base + _LOCK_SUFFIX), os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)


class ShmTracker:
    """Remember the shared-memory files a set of processes owns; remove them once orphaned.

    Made before the processes start, it notes what ``/dev/shm`` already holds: a port
    segment without lock file is removed only if it appeared after that.
    """

    def __init__(self) -> None:
        self.files: set[str] = set()
        #: every file ever seen owned by the tracked processes
        self.seen: set[str] = set()
        #: port segments without lock file that the tracked processes mapped
        self.ports: set[str] = set()
        try:
            self.baseline = set(os.listdir(SHM_DIR))
        except OSError:
            self.baseline = set()

    def track(self, pids) -> None:
        """Add the files the given (live) processes own, and the ports they map, now."""
        for pid in pids:
            owned = owned_files(pid)
            self.files |= owned
            self.seen |= owned
            self.ports |= mapped_ports(pid) - self.baseline

    def _orphan_ports(self) -> list[str]:
        """Tracked lock-less port segments that exist and that no live process maps."""
        candidates = [b for b in self.ports if (SHM_DIR / b).exists()
                      and not (SHM_DIR / (b + _LOCK_SUFFIX)).exists()]
        if not candidates:
            return []
        mapped = _mapped_by_anyone()
        return sorted(b for b in candidates if b not in mapped)

    def cleanup(self) -> list[str]:
        """Remove the tracked files whose owner is gone; the names removed."""
        removed = []
        orphans = set(self._orphan_ports())
        for base in sorted(self.files) + sorted(orphans):
            if base not in orphans and not lock_is_free(base):
                continue            # alive (or taken over by a live process)
            for name in (base, f"sem.{base}_mutex", base + _LOCK_SUFFIX):
                try:
                    (SHM_DIR / name).unlink()
                    removed.append(name)
                except FileNotFoundError:
                    pass
                except OSError:
                    pass
            self.files.discard(base)
            self.ports.discard(base)
        return removed

    def leftovers(self) -> list[str]:
        """What the tracked processes left that nobody holds (empty after :meth:`cleanup`
        once they are all gone): owned files with a free lock, and orphan port segments."""
        stale = [b for b in self.seen if (SHM_DIR / b).exists() and lock_is_free(b)]
        return sorted(stale + self._orphan_ports())


def restart_profile(base: str | Path, dest: str | Path, participant_id: int | None = None) -> Path:
    """A copy of the Fast DDS profile ``base`` that gives the participant a fresh id.

    For a process restarted after it was killed. With an automatic id the new participant
    takes the lowest free one, usually its predecessor's, hence the same shared-memory port;
    opening that stale port can fail on a loaded machine (``Failed init_port …:
    open_and_lock_file failed``, Fast DDS issue 6117), and the process then receives nothing
    (seen: a restarted relay deaf for 120 s in 2 of 10 fault-test runs under CPU load). A
    fresh id means fresh ports.

    Parameters
    ----------
    base : path
        The profile the process would have used (``config/fastdds_tcopc.xml``).
    dest : path
        File to write.
    participant_id : int, optional
        Default: random in 120 … 999, far above the ids of a run's processes (0 … M + 4).

    Returns
    -------
    Path
        ``dest``; point ``FASTRTPS_DEFAULT_PROFILES_FILE`` and ``FASTDDS_DEFAULT_PROFILES_FILE``
        at it in the restarted process' environment.
    """
    pid = random.SystemRandom().randint(120, 999) if participant_id is None \
        else int(participant_id)
    text = Path(base).read_text(encoding="utf-8")
    text, n = re.subn(r"(<participant\b[^>]*>\s*<rtps>)",
                      rf"\1\n      <participantID>{pid}</participantID>", text, count=1)
    if n != 1:
        raise ValueError(f"{base}: expected a <participant> profile with an <rtps> element")
    out = Path(dest)
    out.write_text(text, encoding="utf-8")
    return out
