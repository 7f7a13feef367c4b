"""What a bank node publishes, serialized by the node: CDR bytes handed to ``Publisher.publish``.

rclpy converts a message object to its C form at every ``publish``, field by
field; given ``bytes`` it hands them to the middleware as they are
(``publish_raw``).  The bytes are the ones ``rclpy.serialization`` gives for
the same message (checked at construction and in ``tests/test_host_states.py``),
so every subscriber, ``ros2 topic echo`` included, sees the same messages.
The conversion is the part of a publish a host pays per agent and per tick,
and for a host's ``/states`` array most of it is the layout's two nested
messages.

>>> wire = Float64Wire()
>>> [len(b) for b in wire.encode(np.array([1.0, 2.5]))]
[12, 12]
"""

from __future__ import annotations

import array
from collections.abc import Sequence

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from ftrc_core import topics
from ftrc_core.observer import pack_states


def _byte_order(encapsulation: bytes | bytearray) -> str:
    """numpy's byte order of a CDR encapsulation header (its second byte: 1 little, 0 big endian)."""
    return '<' if encapsulation[1] == 1 else '>'


class Float64Wire:
    """``std_msgs/Float64`` messages as CDR bytes: the 4-byte encapsulation header, then the double."""

    def __init__(self) -> None:
        template = serialize_message(Float64(data=0.0))
        self.header = template[:4]
        self.dtype = np.dtype(f'{_byte_order(template)}f8')
        if len(template) != 12:
            raise RuntimeError(f'std_msgs/Float64 serializes to {len(template)} bytes here, not 12')

    def encode(self, values: np.ndarray) -> list[bytes]:
        """One serialized message per value [state units]."""
        body = np.ascontiguousarray(values, dtype=self.dtype).tobytes()
        header = self.header
        return [header + body[k:k + 8] for k in range(0, len(body), 8)]


class StatesWire:
    """A host's ``/states`` (:func:`ftrc_core.topics.host_states_topic`) as CDR bytes.

    The layout (2 rows: ids, states; one column per agent) is serialized once;
    the data, the message's last field, is the last ``16 m`` bytes and is
    rewritten at each :meth:`encode`.
    """

    def __init__(self, ids: Sequence[int]) -> None:
        self.ids = tuple(ids)
        m = len(self.ids)
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=topics.STATES_ROWS_LABEL, size=2, stride=2 * m),
                          MultiArrayDimension(label=topics.STATES_COLUMNS_LABEL, size=m, stride=m)]
        msg.data = array.array('d', pack_states(self.ids, np.zeros(m)).tolist())
        self.template = bytearray(serialize_message(msg))
        self.dtype = np.dtype(f'{_byte_order(self.template)}f8')
        self.data = np.frombuffer(self.template, dtype=self.dtype, count=2 * m,
                                  offset=len(self.template) - 16 * m)
        check = deserialize_message(self.encode(np.arange(m, dtype=np.float64)), Float64MultiArray)
        if list(check.data) != pack_states(self.ids, np.arange(m, dtype=np.float64)).tolist():
            raise RuntimeError('std_msgs/Float64MultiArray: the data is not the last field of its CDR here')

    def encode(self, states: np.ndarray) -> bytes:
        """The serialized message of the hosted agents' ``states`` [state units], in bank order."""
        self.data[len(self.ids):] = states
        return bytes(self.template)


__all__ = ['Float64Wire', 'StatesWire']
