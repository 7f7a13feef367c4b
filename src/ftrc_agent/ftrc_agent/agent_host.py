"""Several agent nodes in one process on one executor (``--nodes-per-process``).

For networks larger than one process per node allows on a small machine::

    python -m ftrc_agent.agent_host --agents 1,3,4 --ros-args --params-file agents.yaml

The parameter file holds one ``/ftrc/agent_<i>`` section per agent.
"""

from __future__ import annotations

import argparse
import sys

from rclpy.utilities import remove_ros_args

from ftrc_core import topics

from .agent_node import AgentNode
from .ros_common import spin_nodes


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--agents', required=True, help='comma-separated agent ids hosted by this process')
    options = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        agents = [int(a) for a in options.agents.split(',') if a]
    except ValueError:
        parser.error(f'--agents {options.agents!r}: expected comma-separated integers')
    return spin_nodes(lambda: [AgentNode(topics.node_name(a)) for a in agents], argv)


if __name__ == '__main__':
    raise SystemExit(main())
