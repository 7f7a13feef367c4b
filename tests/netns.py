"""Test hosts in network namespaces: a bridge in a 'switch' namespace, one veth pair per host.

Only for the tests: every namespace, link and address is created here and
removed in ``close()``.  Addresses are in 10.231.<k>.0/24 inside these
namespaces only; no traffic leaves them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence


def run(*command: str) -> None:
    subprocess.run(command, check=True, capture_output=True, text=True, timeout=30)


def can_make_namespaces() -> str | None:
    """None if namespaces and iptables work here, else the reason they do not."""
    if os.geteuid() != 0:
        return 'not root: cannot create network namespaces'
    if shutil.which('ip') is None:
        return 'no ip command (iproute2)'
    if shutil.which('iptables') is None:
        return 'no iptables'
    probe = f'ftrcprobe{os.getpid() % 100000}'
    try:
        run('ip', 'netns', 'add', probe)
        run('ip', 'netns', 'exec', probe, 'iptables', '-L', '-n')
    except (subprocess.CalledProcessError, OSError) as err:
        return f'network namespaces or iptables unavailable: {getattr(err, "stderr", err)}'
    finally:
        subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)
    return None


class Hosts:
    """``hosts`` namespaces joined by a bridge; ``exec_prefix(name)`` runs a command inside one."""

    def __init__(self, names: Sequence[str], subnet: int) -> None:
        tag = os.getpid() % 10000
        self.prefix = f'ftrc{tag}'
        self.switch = f'{self.prefix}sw'
        self.names = {name: f'{self.prefix}{name}' for name in names}
        self.addresses: dict[str, str] = {}
        self.created: list[str] = []
        try:
            self._build(subnet)
        except BaseException:
            self.close()
            raise

    def _build(self, subnet: int) -> None:
        run('ip', 'netns', 'add', self.switch)
        self.created.append(self.switch)
        run('ip', 'netns', 'exec', self.switch, 'ip', 'link', 'add', 'br0', 'type', 'bridge')
        run('ip', 'netns', 'exec', self.switch, 'ip', 'link', 'set', 'br0', 'up')
        for index, (name, ns) in enumerate(self.names.items(), start=1):
            run('ip', 'netns', 'add', ns)
            self.created.append(ns)
            host_end, switch_end = f'{self.prefix}{name}h', f'{self.prefix}{name}s'
            run('ip', 'link', 'add', host_end, 'type', 'veth', 'peer', 'name', switch_end)
            run('ip', 'link', 'set', host_end, 'netns', ns)
            run('ip', 'link', 'set', switch_end, 'netns', self.switch)
            run('ip', 'netns', 'exec', self.switch, 'ip', 'link', 'set', switch_end, 'master', 'br0')
            run('ip', 'netns', 'exec', self.switch, 'ip', 'link', 'set', switch_end, 'up')
            address = f'10.231.{subnet}.{index}'
            self.addresses[name] = address
            run('ip', 'netns', 'exec', ns, 'ip', 'addr', 'add', f'{address}/24', 'dev', host_end)
            run('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', host_end, 'up')
            run('ip', 'netns', 'exec', ns, 'ip', 'link', 'set', 'lo', 'up')
            run('ip', 'netns', 'exec', ns, 'ip', 'route', 'add', '224.0.0.0/4', 'dev', host_end)

    def exec_prefix(self, name: str) -> list[str]:
        return ['ip', 'netns', 'exec', self.names[name]]

    def iptables(self, name: str, *rule: str) -> None:
        run(*self.exec_prefix(name), 'iptables', *rule)

    def close(self) -> None:
        for ns in reversed(self.created):
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True, timeout=30)
        self.created.clear()
