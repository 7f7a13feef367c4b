"""The QoS contract of the project's topics: one table, an rclpy and a rosbags form of each row.

=================  ============  =====  ===============  ==========================================
role               reliability   depth  durability       why
=================  ============  =====  ===============  ==========================================
value publisher    RELIABLE      10     VOLATILE         a recorder asking for reliability gets
                                                         every ``/g``, ``/g/to_<j>``, ``/state``,
                                                         a host's ``/states``
value subscriber   BEST_EFFORT   1      VOLATILE         a control loop (or the monitor, without
                                                         a bag) wants the latest value, never a
                                                         queue, never a retransmission
start              RELIABLE      1      TRANSIENT_LOCAL  ``/ftrc/start`` is latched: a node that
                                                         joins late still learns the start time
status             RELIABLE      10     VOLATILE         ``*/status`` and ``/ftrc/monitor/*``
record             RELIABLE      200    VOLATILE         the recorder, deep enough for a burst
=================  ============  =====  ===============  ==========================================

History is KEEP_LAST everywhere.  Any subscriber with the ROS default QoS
(RELIABLE, VOLATILE), such as ``ros2 topic echo``, matches every publisher.

>>> START.depth, START.latched, publisher_qos('/ftrc/start') is START
(1, True, True)
>>> publisher_qos('/ftrc/agent_3/status').name, publisher_qos('/ftrc/agents_1_50/states').name
('status', 'value publisher')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ftrc_core import topics

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile
    from rosbags.interfaces import Qos

#: What rosbag2 writes for an infinite deadline, lifespan or lease ("never").
_INFINITE_S, _INFINITE_NS = 9223372036, 854775807


@dataclass(frozen=True, slots=True)
class QosRole:
    """One row of the QoS table.

    Parameters
    ----------
    name
        The role, as in the module's table.
    reliable
        RELIABLE if true, else BEST_EFFORT.
    depth
        KEEP_LAST depth [messages].
    latched
        TRANSIENT_LOCAL if true, else VOLATILE.
    """

    name: str
    reliable: bool
    depth: int
    latched: bool

    def rclpy(self) -> QoSProfile:
        """A fresh ``rclpy.qos.QoSProfile`` of this row (rclpy profiles are mutable: never shared)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if self.reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if self.latched else DurabilityPolicy.VOLATILE)

    def rosbags(self) -> Qos:
        """The ``rosbags.interfaces.Qos`` of this row, as a bag's ``offered_qos_profiles`` records it."""
        from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

        never = QosTime(sec=_INFINITE_S, nsec=_INFINITE_NS)
        return Qos(history=QosHistory.KEEP_LAST, depth=self.depth,
                   reliability=QosReliability.RELIABLE if self.reliable else QosReliability.BEST_EFFORT,
                   durability=QosDurability.TRANSIENT_LOCAL if self.latched else QosDurability.VOLATILE,
                   deadline=never, lifespan=never, liveliness=QosLiveliness.AUTOMATIC,
                   liveliness_lease_duration=never, avoid_ros_namespace_conventions=False)


VALUE_PUBLISHER = QosRole('value publisher', reliable=True, depth=10, latched=False)
VALUE_SUBSCRIBER = QosRole('value subscriber', reliable=False, depth=1, latched=False)
START = QosRole('start', reliable=True, depth=1, latched=True)
STATUS = QosRole('status', reliable=True, depth=10, latched=False)
RECORD = QosRole('record', reliable=True, depth=200, latched=False)

#: Every row of the table, in its order.
ROLES = (VALUE_PUBLISHER, VALUE_SUBSCRIBER, START, STATUS, RECORD)


def publisher_qos(topic: str) -> QosRole:
    """The row the project's own publisher of ``topic`` uses (for replays, tools and the bag's metadata)."""
    if topic == topics.START_TOPIC:
        return START
    if topic.endswith('/status') or topic.startswith(topics.NAMESPACE + '/monitor/'):
        return STATUS
    return VALUE_PUBLISHER

