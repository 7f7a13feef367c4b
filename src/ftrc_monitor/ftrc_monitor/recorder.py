"""A rosbag2 recorder built on ``rosbags``: serialized bytes in, standard bags out.

MCAP (default) or sqlite3 storage.  Messages are written as they were
received (CDR bytes), with the receive time in integer nanoseconds as the bag
timestamp.  :meth:`BagRecorder.flush` pushes everything written so far to
disk (it closes the pending MCAP chunk, or commits the sqlite3 transaction),
so a recorder killed between flushes loses only what came after the last one.
The scenario is stored in the bag's ``custom_data`` (key ``ftrc.scenario``)
and, from the first moment, as ``scenario.yaml`` inside the bag folder.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError
from rosbags.typesys import Stores, get_typestore

from .errors import RecorderError

BAG_VERSION = 9
SCENARIO_KEY = 'ftrc.scenario'
_INFINITE = QosTime(sec=9223372036, nsec=854775807)

#: What the project's publishers offer (see ftrc_agent.ros_common).
OFFERED_QOS = {
    'value': Qos(history=QosHistory.KEEP_LAST, depth=10, reliability=QosReliability.RELIABLE,
                 durability=QosDurability.VOLATILE, deadline=_INFINITE, lifespan=_INFINITE,
                 liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INFINITE,
                 avoid_ros_namespace_conventions=False),
    'start': Qos(history=QosHistory.KEEP_LAST, depth=1, reliability=QosReliability.RELIABLE,
                 durability=QosDurability.TRANSIENT_LOCAL, deadline=_INFINITE, lifespan=_INFINITE,
                 liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INFINITE,
                 avoid_ros_namespace_conventions=False),
}


class BagRecorder:
    """Write a rosbag2 bag; use as a context manager so it is always closed.

    Parameters
    ----------
    path
        Bag folder to create (must not exist).
    storage
        ``mcap`` or ``sqlite3``.
    topics
        ``(topic, msgtype)`` pairs, msgtype like ``std_msgs/msg/Float64``.
    scenario_yaml
        Text of the scenario that made the run.
    """

    def __init__(self, *, path: Path, storage: str, topics: Sequence[tuple[str, str]], scenario_yaml: str) -> None:
        if storage not in ('mcap', 'sqlite3'):
            raise RecorderError(f"bag storage must be 'mcap' or 'sqlite3', got {storage!r}")
        self.path = Path(path)
        self.storage = storage
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=plugin)
        self._writer.set_custom_data(SCENARIO_KEY, scenario_yaml)
        try:
            self._writer.open()
        except WriterError as err:
            raise RecorderError(f'{self.path}: cannot create the bag ({err})') from err
        except OSError as err:
            raise RecorderError(f'{self.path}: cannot create the bag ({err.strerror})') from err
        (self.path / 'scenario.yaml').write_text(scenario_yaml, encoding='utf-8')
        self._connections = {}
        for topic, msgtype in topics:
            qos = OFFERED_QOS['start' if topic.endswith('/start') else 'value']
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self._typestore, offered_qos_profiles=[qos])
        self.messages = 0
        self.closed = False

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message received at ``timestamp_ns`` [ns since the epoch]."""
        self._writer.write(self._connections[topic], timestamp_ns, data)
        self.messages += 1

    def flush(self) -> None:
        """Push everything written so far to disk."""
        storage = self._writer.storage
        if storage is None:
            return
        close_chunk = getattr(storage, 'close_chunk', None)
        if close_chunk is not None:  # MCAP: the pending chunk lives in memory until closed
            if storage.chunk.bio.tell():
                close_chunk()
            storage.bio.flush()
        conn = getattr(storage, 'conn', None)
        if conn is not None:  # sqlite3
            conn.commit()

    def close(self) -> None:
        """Close the bag and write ``metadata.yaml`` (idempotent)."""
        if not self.closed:
            self.closed = True
            self._writer.close()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()
