"""Topic names of the public contract (ROS conventions, all under ``/ftrc``).

Pure strings, no ROS import: the nodes, the runner, the recorder and the
offline analysis agree on names through these functions.

>>> g_topic(3), state_topic(3), edge_topic(13, 4)
('/ftrc/agent_3/g', '/ftrc/agent_3/state', '/ftrc/agent_13/g/to_4')
>>> host_states_topic('agents_1_50')
'/ftrc/agents_1_50/states'
"""

from __future__ import annotations

import re

NAMESPACE = '/ftrc'
START_TOPIC = '/ftrc/start'
MONITOR_V_TOPIC = '/ftrc/monitor/v'
MONITOR_MAX_TOPIC = '/ftrc/monitor/max'
MONITOR_MIN_TOPIC = '/ftrc/monitor/min'
MONITOR_STATUS_TOPIC = '/ftrc/monitor/status'
#: What the monitor publishes: V, M, m and its status.
MONITOR_TOPICS = (MONITOR_V_TOPIC, MONITOR_MAX_TOPIC, MONITOR_MIN_TOPIC, MONITOR_STATUS_TOPIC)

FLOAT64 = 'std_msgs/msg/Float64'
STRING = 'std_msgs/msg/String'
HEADER = 'std_msgs/msg/Header'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
#: How a host's ``/states`` names its two rows (``layout.dim[0].label``): agent ids, then their states.
STATES_ROWS_LABEL = 'id|state'
#: ``layout.dim[1].label`` of a host's ``/states``: one column per hosted agent.
STATES_COLUMNS_LABEL = 'agent'

_AGENT_TOPIC = re.compile(r'^/ftrc/agent_(\d+)/(g|state|status)$')


def g_topic(agent: int) -> str:
    """``g(x_i)`` as sent to the out-neighbours (std_msgs/Float64)."""
    return f'{NAMESPACE}/agent_{agent}/g'


def state_topic(agent: int) -> str:
    """The true state ``x_i``, for observers only (std_msgs/Float64)."""
    return f'{NAMESPACE}/agent_{agent}/state'


def status_topic(agent: int) -> str:
    """JSON status of a node: readiness, rate, counters (std_msgs/String)."""
    return f'{NAMESPACE}/agent_{agent}/status'


def host_states_topic(host: str) -> str:
    """Every state of an agent host's agents in one message, for observers (std_msgs/Float64MultiArray).

    ``host`` is the host's node name (``agents_<first>_<last>``).  The array is
    2 x m, row-major: row 0 the agent ids, row 1 their states ``x_i``, in bank
    order (:func:`ftrc_core.observer.pack_states`), published once per tick
    beside each agent's own ``/state``.
    """
    return f'{NAMESPACE}/{host}/states'


def edge_topic(sender: int, recipient: int) -> str:
    """A Byzantine sender's private stream to one recipient (std_msgs/Float64)."""
    return f'{NAMESPACE}/agent_{sender}/g/to_{recipient}'


def parse_agent_topic(topic: str) -> tuple[int, str] | None:
    """``(agent, kind)`` for ``/ftrc/agent_<i>/{g,state,status}``, else None.

    >>> parse_agent_topic('/ftrc/agent_7/state'), parse_agent_topic('/other')
    ((7, 'state'), None)
    """
    match = _AGENT_TOPIC.match(topic)
    return (int(match.group(1)), match.group(2)) if match else None
