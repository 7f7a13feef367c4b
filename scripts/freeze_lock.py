"""Print a pip lock of the running interpreter's pip-installed distributions.

The ROS 2 wheels carry egg-info folders of their inner packages (std_msgs,
rclpy, ...) that are not on PyPI; `pip freeze` lists them and a lock that
pins them cannot be installed.  Only distributions that pip itself installed
(an INSTALLER file saying so) are printed.  Used by `make lock`.
"""

from __future__ import annotations

import importlib.metadata
import sys


def main() -> int:
    pins = set()
    for dist in importlib.metadata.distributions():
        if (dist.read_text('INSTALLER') or '').strip() != 'pip':
            continue
        name = dist.metadata['Name']
        if name.lower() in {'pip', 'ftrc-core', 'ftrc_core'}:
            continue
        if (dist.read_text('direct_url.json') or '').strip():
            continue  # editable or local installs are not pinned
        pins.add(f'{name}=={dist.version}')
    sys.stdout.write(''.join(f'{pin}\n' for pin in sorted(pins, key=str.lower)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
