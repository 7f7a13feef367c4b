"""The message type of every project topic, decided in one place.

``/ftrc/start`` carries a ``std_msgs/Header`` (the start time and the run
id), every ``.../status`` a ``std_msgs/String`` (one JSON line), an agent
host's ``.../states`` a ``std_msgs/Float64MultiArray`` (its agents' ids and
states, :func:`ftrc_core.topics.host_states_topic`), every other ``/ftrc``
topic a ``std_msgs/Float64`` (``g`` values, states, ``V``, ``M``, ``m``).
:func:`message_type` is pure and ROS-free (it could live in
``ftrc_core.topics``); :func:`message_class` maps a type name to its rclpy
class.

>>> message_type('/ftrc/start'), message_type('/ftrc/agent_3/status'), message_type('/ftrc/agent_3/g/to_4')
('std_msgs/msg/Header', 'std_msgs/msg/String', 'std_msgs/msg/Float64')
>>> message_type('/ftrc/agents_1_50/states')
'std_msgs/msg/Float64MultiArray'
"""

from __future__ import annotations

from typing import Any

from ftrc_core import topics

#: The types the project publishes (``package/msg/Name``).
MESSAGE_TYPES = (topics.FLOAT64, topics.STRING, topics.HEADER, topics.FLOAT64_MULTI_ARRAY)


def message_type(topic: str) -> str:
    """The ``package/msg/Name`` type of a project topic.

    Raises
    ------
    ValueError
        ``topic`` is not under ``/ftrc``: the contract says nothing about it.
    """
    if topic == topics.START_TOPIC:
        return topics.HEADER
    if not topic.startswith(topics.NAMESPACE + '/'):
        raise ValueError(f'topic {topic!r}: not a topic of this project (not under {topics.NAMESPACE}/)')
    if topic.endswith('/status'):
        return topics.STRING
    if topic.endswith('/states'):
        return topics.FLOAT64_MULTI_ARRAY
    return topics.FLOAT64


def message_class(msgtype: str) -> Any:
    """The rclpy message class of one of :data:`MESSAGE_TYPES` (``std_msgs/msg/Float64`` -> ``Float64``).

    Raises
    ------
    ValueError
        ``msgtype`` is not a type this project publishes.
    """
    from std_msgs.msg import Float64, Float64MultiArray, Header, String

    classes: dict[str, Any] = {topics.FLOAT64: Float64, topics.STRING: String, topics.HEADER: Header,
                               topics.FLOAT64_MULTI_ARRAY: Float64MultiArray}
    try:
        return classes[msgtype]
    except KeyError:
        raise ValueError(f'message type {msgtype!r}: not one of {", ".join(MESSAGE_TYPES)}') from None


def topic_class(topic: str) -> Any:
    """The rclpy message class of a project topic: ``message_class(message_type(topic))``."""
    return message_class(message_type(topic))
