"""Reading FTRC bags back: rosbag2 folders (MCAP or sqlite3), single files, and truncated ones.

A complete bag (a folder with ``metadata.yaml``) is read with ``rosbags``.  A
bag whose recorder was killed has no ``metadata.yaml`` and, for MCAP, no
summary section: its closed chunks are read with the ``mcap`` stream reader
up to the first damaged record; a sqlite3 file is read directly.  The
scenario comes from ``custom_data['ftrc.scenario']`` or, failing that, from
the ``scenario.yaml`` the recorder writes into the bag folder at once.
"""

from __future__ import annotations

import json
import sqlite3
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from rosbags.typesys import Stores, get_typestore

from ftrc_core import topics
from ftrc_core.timing import stamp_ns

SCENARIO_KEY = 'ftrc.scenario'


class BagReadError(Exception):
    """The path is not a bag that can be read at all."""


@dataclass
class Series:
    """Receive times [ns since the epoch] and values of one Float64 topic."""

    times_ns: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        order = np.argsort(np.asarray(self.times_ns, dtype=np.int64), kind='stable')
        return (np.asarray(self.times_ns, dtype=np.int64)[order], np.asarray(self.values, dtype=np.float64)[order])


@dataclass
class BagData:
    """Everything an FTRC analysis needs from one bag."""

    path: Path
    storage: str
    complete: bool
    scenario_yaml: str | None
    start_ns: int | None = None
    run_id: str = ''
    floats: dict[str, Series] = field(default_factory=lambda: defaultdict(Series))
    statuses: dict[str, list[tuple[int, dict[str, object]]]] = field(default_factory=lambda: defaultdict(list))
    message_count: int = 0
    topic_types: dict[str, str] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    @property
    def ftrc_topics(self) -> list[str]:
        return sorted(t for t in self.topic_types if t.startswith(topics.NAMESPACE + '/'))


def _files(path: Path) -> tuple[Path, str, Path | None]:
    """(bag folder or file, storage, metadata.yaml or None)."""
    if not path.exists():
        raise BagReadError(f'{path}: no such file or folder')
    if path.is_file():
        storage = 'mcap' if path.suffix == '.mcap' else 'sqlite3' if path.suffix == '.db3' else ''
        if not storage:
            raise BagReadError(f'{path}: not a bag (expected a folder, a .mcap or a .db3 file)')
        meta = path.parent / 'metadata.yaml'
        return path, storage, meta if meta.exists() else None
    meta = path / 'metadata.yaml'
    data = sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))
    if not data:
        raise BagReadError(f'{path}: no .mcap or .db3 file in the folder: an empty or foreign folder, not a bag')
    storage = 'mcap' if data[0].suffix == '.mcap' else 'sqlite3'
    return (path if meta.exists() else data[0]), storage, meta if meta.exists() else None


def read_bag(path: Path) -> BagData:
    """Read a bag; raise :class:`BagReadError` only when nothing can be read."""
    target, storage, meta = _files(Path(path))
    folder = target if target.is_dir() else target.parent
    scenario_yaml = None
    if meta is not None:
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            scenario_yaml = (info.get('custom_data') or {}).get(SCENARIO_KEY)
        except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
            raise BagReadError(f'{meta}: unreadable metadata ({err})') from err
    if scenario_yaml is None and (folder / 'scenario.yaml').exists():
        scenario_yaml = (folder / 'scenario.yaml').read_text(encoding='utf-8')
    bag = BagData(path=Path(path), storage=storage, complete=meta is not None, scenario_yaml=scenario_yaml)
    if scenario_yaml is None:
        bag.problems.append('no scenario in the metadata (custom_data ftrc.scenario) nor a scenario.yaml beside it')
    if meta is None:
        bag.problems.append('no metadata.yaml: the recorder did not close the bag (killed?); reading what was flushed')
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for topic, msgtype, timestamp, raw in _messages(target, storage, meta, bag):
        bag.message_count += 1
        bag.topic_types.setdefault(topic, msgtype)
        try:
            msg = typestore.deserialize_cdr(raw, msgtype)
        except Exception as err:  # noqa: BLE001 - a damaged message is reported, the rest is read
            bag.problems.append(f'{topic}: a message at {timestamp} ns does not decode ({err})')
            continue
        if msgtype == topics.FLOAT64:
            series = bag.floats[topic]
            series.times_ns.append(timestamp)
            series.values.append(float(msg.data))
        elif msgtype == topics.STRING and topic.endswith('/status'):
            try:
                bag.statuses[topic].append((timestamp, json.loads(msg.data)))
            except ValueError:
                pass
        elif msgtype == topics.HEADER and topic == topics.START_TOPIC:
            bag.start_ns = stamp_ns(msg.stamp)
            bag.run_id = msg.frame_id
    if bag.message_count == 0:
        bag.problems.append('the bag holds no message')
    elif not bag.ftrc_topics:
        bag.problems.append('no /ftrc topic in the bag: not a bag of this project')
    return bag


def _messages(target: Path, storage: str, meta: Path | None, bag: BagData) -> Iterator[tuple[str, str, int, bytes]]:
    """Every message of the bag as (topic, msgtype, receive time [ns], CDR bytes), problems noted in ``bag``."""
    if meta is not None and target.is_dir():
        return _rosbags_messages(target)
    if storage == 'mcap':
        return _mcap_stream_messages(target if target.is_file() else next(target.glob('*.mcap')), bag)
    return _sqlite_messages(target if target.is_file() else next(target.glob('*.db3')), bag)


def raw_messages(path: Path) -> tuple[list[tuple[str, str, int, bytes]], list[str]]:
    """All messages of a bag in receive-time order, and the problems met reading it (for replays)."""
    target, storage, meta = _files(Path(path))
    sink = BagData(path=Path(path), storage=storage, complete=meta is not None, scenario_yaml=None)
    messages = sorted(_messages(target, storage, meta, sink), key=lambda m: m[2])
    return messages, sink.problems


def _rosbags_messages(folder: Path) -> Iterator[tuple[str, str, int, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(folder) as reader:
        for connection, timestamp, raw in reader.messages():
            yield connection.topic, connection.msgtype, timestamp, bytes(raw)


def _mcap_stream_messages(file: Path, bag: BagData) -> Iterator[tuple[str, str, int, bytes]]:
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with file.open('rb') as stream:
        reader = StreamReader(stream)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ''))
                elif isinstance(record, Message) and record.channel_id in channels:
                    topic, msgtype = channels[record.channel_id]
                    yield topic, msgtype, record.log_time, bytes(record.data)
        except Exception as err:  # noqa: BLE001 - a truncated file ends in a damaged record
            bag.problems.append(f'{file.name}: truncated after the last complete chunk ({type(err).__name__})')


def _sqlite_messages(file: Path, bag: BagData) -> Iterator[tuple[str, str, int, bytes]]:
    try:
        db = sqlite3.connect(f'file:{file}?mode=ro', uri=True)
        rows = db.execute('SELECT topics.name, topics.type, messages.timestamp, messages.data FROM messages '
                          'JOIN topics ON messages.topic_id = topics.id ORDER BY messages.timestamp')
        for topic, msgtype, timestamp, data in rows:
            yield topic, msgtype, int(timestamp), bytes(data)
    except sqlite3.DatabaseError as err:
        bag.problems.append(f'{file.name}: sqlite3 error ({err}); read up to it')
