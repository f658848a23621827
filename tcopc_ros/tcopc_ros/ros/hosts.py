"""Emulated hosts for multi-host runs: one Linux network namespace per process (no rclpy).

``run_network --hosts netns`` runs every process of a run on its own emulated host:

- a *switch* namespace holds a Linux bridge ``br0`` (nothing is added to the machine's own
  network namespace: every link is created from inside the switch namespace);
- each host is a namespace with ``lo`` up and an ``eth0`` — one end of a veth pair whose
  other end is a port of the bridge — addressed from a private range (``10.77.0.0/24`` by
  default) that exists only inside these namespaces, plus a multicast route for DDS
  discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` there);
- the processes use a UDP-only Fast DDS profile (no shared-memory transport), so every
  sample crosses the virtual wire as UDP; :meth:`EmulatedHosts.counters` reads each host's
  ``eth0`` packet counters to prove it.

What is created is written to a marker file *before* it is created
(``/run/tcopc_ros/hosts-<token>.json``: the runner's PID and start time and every
namespace name), and :meth:`EmulatedHosts.destroy` removes it all. A runner killed with
SIGKILL cannot clean up; the next start calls :func:`clean_stale`, which removes what the
markers of *dead* runners list — and never anything else.

Needs root (``CAP_SYS_ADMIN``) and ``ip`` from iproute2; :func:`check_supported` says in
one line what is missing.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from ..errors import TcopcError

__all__ = ["HostsError", "Host", "EmulatedHosts", "check_supported", "clean_stale",
           "MARKER_DIR", "PREFIX"]

#: Where the markers of the namespaces a runner creates are kept.
MARKER_DIR = Path(os.environ.get("TCOPC_HOSTS_DIR", "/run/tcopc_ros"))
#: Every namespace this module creates starts with this.
PREFIX = "tcopc-"
#: The private /24 the hosts' addresses come from (inside the namespaces only).
SUBNET = os.environ.get("TCOPC_HOSTS_SUBNET", "10.77.0")


class HostsError(TcopcError):
    """Emulated hosts cannot be set up here (not root, no network namespaces, no ``ip``)."""


@dataclass(frozen=True)
class Host:
    """One emulated host: the process role, its namespace and address."""

    role: str
    namespace: str
    address: str
    interface: str = "eth0"

    def to_dict(self) -> dict:
        return {"role": self.role, "namespace": self.namespace, "address": self.address,
                "interface": self.interface}


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30,
                          check=check)


def check_supported() -> None:
    """Raise :class:`HostsError` (one line) unless network namespaces can be made here."""
    if shutil.which("ip") is None:
        raise HostsError("--hosts netns: expected the 'ip' command (iproute2) on PATH, "
                         "got none")
    if os.geteuid() != 0:
        raise HostsError("--hosts netns: expected root (network namespaces need "
                         "CAP_SYS_ADMIN), got uid " + str(os.geteuid()))
    probe = f"{PREFIX}probe-{secrets.token_hex(3)}"
    res = _ip("netns", "add", probe, check=False)
    if res.returncode != 0:
        raise HostsError("--hosts netns: expected network namespaces to be available, got "
                         f"'ip netns add' failing ({' '.join(res.stderr.split())[:120]})")
    _ip("netns", "del", probe, check=False)


def _start_time(pid: int) -> str | None:
    """A process's start time (jiffies since boot), to tell a PID from its reuse."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as handle:
            return handle.read().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _existing_namespaces() -> set[str]:
    res = _ip("netns", "list", check=False)
    return {line.split()[0] for line in res.stdout.splitlines() if line.strip()}


def clean_stale() -> list[str]:
    """Remove the namespaces listed by the markers of runners that are no longer running.

    Returns the namespaces removed. Markers of live runners, and namespaces no marker
    lists, are left alone.
    """
    removed: list[str] = []
    if not MARKER_DIR.is_dir():
        return removed
    existing = None
    for marker in sorted(MARKER_DIR.glob("hosts-*.json")):
        try:
            data = json.loads(marker.read_text(encoding="utf-8"))
            pid, started = int(data["pid"]), str(data["start_time"])
            names = [n for n in data["namespaces"] if str(n).startswith(PREFIX)]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if _start_time(pid) == started:
            continue            # its runner is alive
        if existing is None:
            existing = _existing_namespaces()
        for name in names:
            if name in existing:
                _ip("netns", "del", name, check=False)
                removed.append(name)
        marker.unlink(missing_ok=True)
    return removed


class EmulatedHosts:
    """The namespaces, bridge and veth pairs of one multi-host run.

    Parameters
    ----------
    roles : list of str
        Process roles (``hub``, ``delay_relay``, ``recorder``, node names, ``runner``),
        one host each.
    """

    def __init__(self, roles: list[str], token: str | None = None) -> None:
        if len(roles) > 250:
            raise HostsError(f"--hosts netns: expected at most 250 hosts, got {len(roles)}")
        self.token = token or secrets.token_hex(4)
        self.switch = f"{PREFIX}{self.token}-switch"
        self.hosts = {role: Host(role, f"{PREFIX}{self.token}-h{k + 1}", f"{SUBNET}.{k + 1}")
                      for k, role in enumerate(roles)}
        self.marker = MARKER_DIR / f"hosts-{self.token}.json"
        self.created: list[str] = []

    @classmethod
    def from_token(cls, token: str) -> EmulatedHosts:
        """The hosts a runner created (its marker names the roles), e.g. to destroy them."""
        marker = MARKER_DIR / f"hosts-{token}.json"
        try:
            roles = list(json.loads(marker.read_text(encoding="utf-8"))["roles"])
        except (OSError, ValueError, KeyError) as exc:
            raise HostsError(f"--hosts netns: expected the marker {marker}, got "
                             f"{type(exc).__name__}") from None
        return cls(roles, token)

    @property
    def namespaces(self) -> list[str]:
        return [self.switch, *(h.namespace for h in self.hosts.values())]

    def create(self) -> None:
        """Write the marker, then create the switch, the hosts and their links."""
        MARKER_DIR.mkdir(parents=True, exist_ok=True)
        self.marker.write_text(json.dumps({
            "pid": os.getpid(), "start_time": _start_time(os.getpid()),
            "namespaces": self.namespaces,
            "roles": {r: h.namespace for r, h in self.hosts.items()}}), encoding="utf-8")
        try:
            self._create()
        except subprocess.CalledProcessError as exc:
            self.destroy()
            raise HostsError(f"--hosts netns: expected to set up the emulated hosts, got "
                             f"'{' '.join(exc.cmd)}' failing "
                             f"({' '.join((exc.stderr or '').split())[:160]})") from None

    def _create(self) -> None:
        sw = self.switch
        _ip("netns", "add", sw)
        self.created.append(sw)
        _ip("-n", sw, "link", "set", "lo", "up")
        _ip("-n", sw, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0")
        _ip("-n", sw, "link", "set", "br0", "up")
        for k, host in enumerate(self.hosts.values()):
            ns, port = host.namespace, f"p{k + 1}"
            _ip("netns", "add", ns)
            self.created.append(ns)
            _ip("-n", sw, "link", "add", port, "type", "veth", "peer", "name", host.interface,
                "netns", ns)
            _ip("-n", sw, "link", "set", port, "master", "br0")
            _ip("-n", sw, "link", "set", port, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", f"{host.address}/24", "dev", host.interface)
            _ip("-n", ns, "link", "set", host.interface, "up")
            # DDS discovery multicasts (239.255.0.1); there is no default route
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", host.interface)

    def prefix(self, role: str) -> list[str]:
        """The command prefix that runs a process on ``role``'s host."""
        return ["ip", "netns", "exec", self.hosts[role].namespace]

    def enter(self, role: str) -> None:
        """Move the calling thread into ``role``'s network namespace (threads it creates
        afterwards, e.g. DDS's, are born there)."""
        import ctypes

        fd = os.open(f"/run/netns/{self.hosts[role].namespace}", os.O_RDONLY)
        try:
            if ctypes.CDLL(None, use_errno=True).setns(fd, 0x40000000) != 0:  # CLONE_NEWNET
                raise HostsError(f"--hosts netns: expected to join the {role} host, got errno "
                                 f"{ctypes.get_errno()}")
        finally:
            os.close(fd)

    def counters(self) -> dict[str, dict[str, int]]:
        """Packets and bytes each host's ``eth0`` sent and received so far."""
        out = {}
        for role, host in self.hosts.items():
            res = _ip("-n", host.namespace, "-s", "-j", "link", "show", host.interface,
                      check=False)
            try:
                stats = json.loads(res.stdout)[0]["stats64"]
                out[role] = {"rx_packets": stats["rx"]["packets"],
                             "tx_packets": stats["tx"]["packets"],
                             "rx_bytes": stats["rx"]["bytes"], "tx_bytes": stats["tx"]["bytes"]}
            except (ValueError, KeyError, IndexError, TypeError):
                out[role] = {}
        return out

    def destroy(self) -> None:
        """Remove every namespace this run created (their links go with them), and the marker."""
        existing = _existing_namespaces()
        for ns in reversed(self.namespaces):
            if ns in existing:
                _ip("netns", "del", ns, check=False)
        self.created = []
        self.marker.unlink(missing_ok=True)

    def describe(self, traffic: bool = True) -> dict:
        """What ``run.json`` records: process → namespace/address, and the transport."""
        out = {"mode": "netns", "switch": self.switch, "subnet": f"{SUBNET}.0/24",
               "hosts": {r: h.to_dict() for r, h in self.hosts.items()},
               "transport": "UDPv4 only (Fast DDS profile config/fastdds_udp.xml), "
                            "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET"}
        if traffic:
            # every host's eth0 since the namespaces were made: the run's whole traffic
            out["traffic"] = self.counters()
        return out


def main(argv: list[str] | None = None) -> int:
    """``python -m tcopc_ros.ros.hosts check|create|destroy|clean-stale`` (the shell runner).

    ``create --roles a,b,...`` prints ``token TOKEN`` and one ``ROLE NAMESPACE ADDRESS`` line
    per host; ``destroy --token TOKEN`` removes them. One-line errors, exit 2.
    """
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m tcopc_ros.ros.hosts")
    ap.add_argument("action", choices=("check", "create", "destroy", "clean-stale"))
    ap.add_argument("--roles", default="")
    ap.add_argument("--token", default="")
    args = ap.parse_args(argv)
    try:
        if args.action == "check":
            check_supported()
        elif args.action == "clean-stale":
            for name in clean_stale():
                print(f"removed {name}")
        elif args.action == "create":
            hosts = EmulatedHosts([r for r in args.roles.split(",") if r])
            hosts.create()
            print(f"token {hosts.token}")
            for role, host in hosts.hosts.items():
                print(f"{role} {host.namespace} {host.address}")
        else:
            EmulatedHosts.from_token(args.token).destroy()
    except HostsError as exc:
        print(f"run_network.sh: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
