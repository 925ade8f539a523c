"""Rosbag2 recording, crash recovery and reading of EHA experiment runs (no rclpy node).

One rosbag2 bag per run (``metadata.yaml`` version 9, MCAP storage, written by
ternaris/rosbags) that ``ros2 bag info``, rosbags' AnyReader and ``mcap`` all open;
:class:`BagRecorder` flushes it every ``flush_period`` and :func:`recover_bag` completes
the bag of a killed recorder; a recorder holds an flock on its MCAP file while it writes,
which recovery respects. Topics and their offered QoS come from
:data:`eha_common.topics.GRAPH_TOPICS`. Layout, crash safety, metadata: docs/nodes.md.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import struct
import time
from collections import defaultdict
from dataclasses import dataclass, field
from functools import cache
from importlib.metadata import PackageNotFoundError as DistributionNotFoundError
from importlib.metadata import version as distribution_version
from operator import attrgetter
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, NoReturn

import numpy as np
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from mcap.exceptions import EndOfFile
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

from eha_common.topics import GRAPH_TOPICS, METADATA_TOPIC, RELIABLE_QOS, STATE_TOPIC

if TYPE_CHECKING:
    from collections.abc import Iterator, Mapping, Sequence

    from mcap.records import McapRecord
    from rosbags.interfaces import Connection
    from rosbags.typesys.store import Typestore

ROSBAG2_VERSION = 9
"""Version of metadata.yaml written (rosbag2 Jazzy)."""


SIDECAR_NAME = 'recording.json'
"""File in the bag directory describing the recording, written when it starts."""

MCAP_MAGIC = b'\x89MCAP0\r\n'
_MCAP_FOOTER_OPCODE = 0x02
_RECORD_PREFIX = struct.Struct('<BQ')

_INFINITE = QosTime(9223372036, 854775807)
"""How rosbag2 writes an unset (infinite) QoS duration."""


def _bag_time(duration_ns: int) -> QosTime:
    return _INFINITE if duration_ns == 0 else QosTime(*divmod(duration_ns, 1_000_000_000))


def bag_qos(qos: QoSProfile) -> Qos:
    """Return the rosbags QoS a bag records for a publisher that offers ``qos``.

    Unset durations (0) and the system-default liveliness are written as the middleware
    resolves them: infinite and automatic.
    """
    liveliness = (QosLiveliness.AUTOMATIC if qos.liveliness == LivelinessPolicy.SYSTEM_DEFAULT
                  else QosLiveliness[qos.liveliness.name])
    return Qos(
        QosHistory[qos.history.name], qos.depth, QosReliability[qos.reliability.name],
        QosDurability[qos.durability.name], _bag_time(qos.deadline.nanoseconds),
        _bag_time(qos.lifespan.nanoseconds), liveliness,
        _bag_time(qos.liveliness_lease_duration.nanoseconds),
        qos.avoid_ros_namespace_conventions,
    )


def node_qos(qos: Qos, depth: int | None = None) -> QoSProfile:
    """Return the rclpy profile of a recorded QoS (history, reliability, durability, depth)."""
    return QoSProfile(
        history=HistoryPolicy[qos.history.name],
        depth=qos.depth if depth is None else depth,
        reliability=ReliabilityPolicy[qos.reliability.name],
        durability=DurabilityPolicy[qos.durability.name],
    )


class TopicSpec(NamedTuple):
    """Type and offered QoS of a recorded topic."""

    msgtype: str
    qos: Qos


BAG_TOPICS: dict[str, TopicSpec] = {
    topic.name: TopicSpec(topic.msgtype, bag_qos(topic.qos)) for topic in GRAPH_TOPICS
}
"""Every graph topic by name, with its type and the offered QoS its bags record."""

DEFAULT_QOS = bag_qos(RELIABLE_QOS)
"""Offered QoS recorded for a topic that is not a graph topic."""


class BagError(Exception):
    """A bag that cannot be used as asked; the message names the bag and the reason."""


class IncompleteBagError(BagError):
    """The bag has no metadata.yaml: its writer was killed or is still recording."""


class BagInUseError(BagError):
    """A recorder (or another recovery) holds the bag's MCAP file: it is being written."""


class MalformedBagError(BagError):
    """The bag's metadata.yaml is not rosbag2 bag metadata."""


class BagWriteError(BagError):
    """The storage refused a write (disk full, file too large, I/O error).

    Attributes:
        error: The OSError of the storage.

    """

    def __init__(self, message: str, error: OSError) -> None:
        super().__init__(message)
        self.error = error


def _locked_by_other(file: Path) -> bool:
    """Tell whether another open file holds an flock on ``file`` (a live writer)."""
    with file.open('rb') as stream:
        try:
            fcntl.flock(stream, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
    return False


def bag_mcaps(path: Path | str) -> list[Path]:
    """Return the MCAP files of a bag directory (whatever its name), sorted."""
    return sorted(Path(path).glob('*.mcap'))


def bag_in_use(path: Path | str) -> bool:
    """Tell whether a recorder (or a recovery) is writing the bag ``path`` right now.

    A recorder holds an flock on its MCAP file from creation to close; the kernel releases
    it when the process dies, so a killed recorder's bag is not in use.
    """
    path = Path(path)
    files = [*bag_mcaps(path), *path.glob('*.mcap.damaged')]
    return any(_locked_by_other(file) for file in files)


def _eha_msg_dir() -> Path:
    """Directory of the eha_msgs .msg files: the installed share, else the source tree."""
    try:
        return Path(get_package_share_directory('eha_msgs')) / 'msg'
    except PackageNotFoundError:
        source = Path(__file__).resolve().parents[3] / 'eha_msgs' / 'msg'
        if not source.is_dir():
            msg = 'eha_msgs: not installed (ament index) and no source tree beside eha_sim'
            raise FileNotFoundError(msg) from None
        return source


@cache
def eha_typestore() -> Typestore:
    """Return rosbags' ROS 2 Jazzy typestore with the eha_msgs types registered."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(_eha_msg_dir().glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'eha_msgs/msg/{path.stem}'))
    typestore.register(types)
    return typestore


def software_version() -> str:
    """Return the installed eha_sim version, or 'source' when run from an uninstalled tree."""
    try:
        return distribution_version('eha_sim')
    except DistributionNotFoundError:
        return 'source'


def _mcap_storage(writer: Writer) -> McapWriter:
    """Return rosbags' MCAP storage of ``writer``, checking the internals used here.

    rosbags 0.11 has no public flush or rewind: the pending chunk lives in
    ``Writer.storage`` (an McapWriter), ``McapWriter.close_chunk()`` appends it to
    ``McapWriter.bio``. This function, :func:`_close_chunk_and_sync`, :class:`_Checkpoint`
    and :func:`_rewind` are the one place that relies on those internals; test_bag checks
    them, so a rosbags release that changes them fails loudly there.
    """
    storage = writer.storage
    if not (
        isinstance(storage, McapWriter)
        and callable(getattr(storage, 'close_chunk', None))
        and isinstance(getattr(storage, 'bio', None), io.BufferedIOBase)
        and isinstance(getattr(storage, 'chunks', None), list)
        and isinstance(getattr(storage, 'channel_stats', None), dict)
    ):
        msg = (
            'rosbags internals changed: Writer.storage is no McapWriter with close_chunk(), '
            'bio, chunks and channel_stats; update eha_sim.bags.store for this rosbags version'
        )
        raise RuntimeError(msg)
    return storage


def _close_chunk_and_sync(writer: Writer) -> None:
    """Write rosbags' pending MCAP chunk to the file, flush it and fsync it."""
    storage = _mcap_storage(writer)
    storage.close_chunk()
    storage.bio.flush()
    os.fsync(storage.bio.fileno())


@dataclass(frozen=True)
class _Checkpoint:
    """What a writer has on disk after a flush: the state a failed write rewinds to."""

    offset: int
    chunks: int
    channel_stats: dict[int, int]
    message_times: tuple[int, int]
    writer_counts: dict[int, int]
    writer_times: tuple[int, int]

    @classmethod
    def take(cls, writer: Writer) -> _Checkpoint:
        storage = _mcap_storage(writer)
        return cls(storage.bio.tell(), len(storage.chunks), dict(storage.channel_stats),
                   (storage.message_start_time, storage.message_end_time),
                   dict(writer.counts), (writer.min_timestamp, writer.max_timestamp))


def _rewind(writer: Writer, checkpoint: _Checkpoint) -> None:
    """Make ``writer`` hold what it held at ``checkpoint``: later messages are dropped.

    The file is cut back to the checkpoint's offset (what a failed write left after it is
    dropped, the bytes still buffered too) and the statistics of the summary and of
    metadata.yaml are those of the messages on disk, so closing afterwards writes a
    complete bag of what was flushed.
    """
    storage = _mcap_storage(writer)
    stale = storage.bio
    with contextlib.suppress(OSError, ValueError):
        stale.raw.close()  # first, so that closing the buffer cannot write what it holds
    with contextlib.suppress(OSError, ValueError):
        stale.close()
    bio = storage.path.open('r+b')
    bio.truncate(checkpoint.offset)
    bio.seek(checkpoint.offset)
    storage.bio = bio
    del storage.chunks[checkpoint.chunks:]
    storage.channel_stats = {cid: checkpoint.channel_stats.get(cid, 0)
                             for cid in storage.channel_stats}  # topics added since: 0
    storage.message_start_time, storage.message_end_time = checkpoint.message_times
    storage.chunk = PendingChunk(2**63 - 1, 0, io.BytesIO(), defaultdict(list))
    writer.counts = {cid: checkpoint.writer_counts.get(cid, 0) for cid in writer.counts}
    writer.min_timestamp, writer.max_timestamp = checkpoint.writer_times


def _write_json_atomically(path: Path, document: object) -> None:
    tmp = path.with_name(path.name + '.tmp')
    with tmp.open('w', encoding='utf8') as stream:
        json.dump(document, stream, indent=1, sort_keys=True)
        stream.flush()
        os.fsync(stream.fileno())
    tmp.replace(path)


def _custom_data(metadata: Mapping[str, object]) -> dict[str, str]:
    return {key: json.dumps(value, sort_keys=True) for key, value in metadata.items()}


def _numpy_dtype(ros_type: str) -> np.dtype | None:
    """Numpy dtype of a numeric ROS primitive, None for string."""
    table = {
        'bool': np.bool_, 'byte': np.uint8, 'char': np.uint8, 'octet': np.uint8,
        'int8': np.int8, 'uint8': np.uint8, 'int16': np.int16, 'uint16': np.uint16,
        'int32': np.int32, 'uint32': np.uint32, 'int64': np.int64, 'uint64': np.uint64,
        'float32': np.float32, 'float64': np.float64,
    }
    if ros_type == 'string':
        return None
    return np.dtype(table[ros_type])


def leaf_fields(typestore: Typestore, msgtype: str) -> list[tuple[str, str]]:
    """Return (dotted path, ROS primitive type) of every field outside arrays and sequences."""
    leaves: list[tuple[str, str]] = []
    for name, (nodetype, spec) in typestore.fielddefs[msgtype][1]:
        if nodetype == Nodetype.NAME:
            leaves += [(f'{name}.{path}', typ) for path, typ in leaf_fields(typestore, spec)]
        elif nodetype == Nodetype.BASE:
            leaves.append((name, spec[0]))
    return leaves


def _column_values(name: str, ros_type: str, column: object, count: int) -> list:
    """Python values of one column (an array of ``count`` values or one scalar for all)."""
    dtype = _numpy_dtype(ros_type)
    if dtype is None:
        if isinstance(column, str):
            return [column] * count
        values = list(column)  # type: ignore[call-overload]
        if not all(isinstance(value, str) for value in values):
            msg = f'columns[{name!r}]: string field needs str or a sequence of str'
            raise ValueError(msg)
    else:
        array = np.asarray(column)
        if dtype.kind in 'iub' and array.dtype.kind not in 'iub':
            msg = f'columns[{name!r}]: {ros_type} field got {array.dtype} values'
            raise ValueError(msg)
        if dtype.kind in 'iu' and array.size and (
            array.min() < np.iinfo(dtype).min or array.max() > np.iinfo(dtype).max
        ):
            msg = f'columns[{name!r}]: values outside the range of {ros_type}'
            raise ValueError(msg)
        if array.ndim == 0:
            return [array.astype(dtype).item()] * count
        values = array.astype(dtype).tolist()
    if len(values) != count:
        msg = f'columns[{name!r}]: {len(values)} values for {count} timestamps'
        raise ValueError(msg)
    return values


def _build_messages(
    typestore: Typestore, msgtype: str, columns: Mapping[str, object], count: int,
    prefix: str = '',
) -> list[object]:
    """Message objects of ``msgtype`` from columns keyed by dotted field path."""
    cls = typestore.types[msgtype]
    values = []
    for name, (nodetype, spec) in typestore.fielddefs[msgtype][1]:
        path = prefix + name
        if nodetype == Nodetype.NAME:
            values.append(_build_messages(typestore, spec, columns, count, path + '.'))
        elif nodetype == Nodetype.BASE:
            values.append(_column_values(path, spec[0], columns[path], count))
        else:
            msg = f'msgtype: {msgtype} field {path} is an array or sequence, not a column'
            raise ValueError(msg)
    return list(map(cls, *values))


class BagRecorder:
    """Writes one crash-safe rosbag2 (MCAP) bag of an experiment run.

    Use as a context manager or call ``close()``; an exception inside the ``with`` block
    still closes the bag, so everything written stays readable. When the storage refuses a
    write (disk full, RLIMIT_FSIZE), the bag is cut back to its last flush and closed:
    :class:`BagWriteError` says so, and the bag holds every message flushed before.

    Attributes:
        path: Bag directory.
        metadata: Run metadata as stored (``software_version`` filled in when absent).
        flush_period: Longest message or wall time between two flushes [s].
        counts: Messages written per topic (after a write error: those in the bag).
        typestore: Types the recorder can serialize.
        error: The write error that closed the bag, None while it records.

    """

    def __init__(
        self,
        path: Path | str,
        metadata: Mapping[str, object],
        flush_period: float = 1.0,
        *,
        start_time_ns: int | None = None,
    ) -> None:
        """Create the bag, its sidecar and the metadata message, and flush them.

        Args:
            path: Bag directory to create; it must not exist.
            metadata: Run metadata (JSON-serializable values): scenario, controller,
                parameters, seed; software_version defaults to the installed eha_sim.
            flush_period: Longest message or wall time between flushes [s], > 0;
                ``math.inf`` flushes only at close (no crash safety, fewest fsyncs).
            start_time_ns: Timestamp of the metadata message, default the wall clock.

        Raises:
            ValueError: A bad argument (named in the message).
            OSError: The bag directory or its files cannot be created.
            BagWriteError: The first flush failed (the bag is left incomplete).

        """
        if not flush_period > 0:
            msg = f'flush_period: must be > 0 s (the most a kill may lose), got {flush_period}'
            raise ValueError(msg)
        self.path = Path(path)
        if self.path.exists():
            msg = f'path: {self.path} exists; a bag is never overwritten'
            raise ValueError(msg)
        self.metadata = {'software_version': software_version(), **metadata}
        try:
            metadata_json = json.dumps(self.metadata, sort_keys=True)
        except TypeError as exc:
            msg = f'metadata: values must be JSON-serializable ({exc})'
            raise ValueError(msg) from None
        self.flush_period = float(flush_period)
        self.typestore = eha_typestore()
        self.counts: dict[str, int] = {}
        self.error: OSError | None = None
        self._connections: dict[str, Connection] = {}
        self._period_ns = round(flush_period * 1e9) if np.isfinite(flush_period) else 2**63
        self._pending = 0
        self._pending_first_ns = 0
        self._last_flush = time.monotonic()
        self._start_time_ns = time.time_ns() if start_time_ns is None else int(start_time_ns)
        self._checkpoint: _Checkpoint | None = None
        self._flushed_counts: dict[str, int] = {}

        self._writer = Writer(
            self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP
        )
        self._writer.open()
        self._lock = (self.path / f'{self.path.name}.mcap').open('rb')
        fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._write_sidecar()
        self.add_topic(METADATA_TOPIC, 'std_msgs/msg/String')
        string = self.typestore.types['std_msgs/msg/String']
        self.write(METADATA_TOPIC, self._start_time_ns, string(metadata_json))
        self.flush()

    @property
    def sidecar_path(self) -> Path:
        """Path of recording.json."""
        return self.path / SIDECAR_NAME

    def _write_sidecar(self) -> None:
        _write_json_atomically(self.sidecar_path, {
            'format': 'eha_sim.bags.store/1',
            'metadata': self.metadata,
            'start_time_ns': self._start_time_ns,
            'flush_period': self.flush_period,
            'topics': [
                {
                    'name': connection.topic,
                    'type': connection.msgtype,
                    'offered_qos_profiles': dump_qos_v9(connection.ext.offered_qos_profiles),
                }
                for connection in self._connections.values()
            ],
        })

    def add_topic(self, topic: str, msgtype: str, qos: Qos | None = None) -> Connection:
        """Register a topic; return its connection (the existing one when already added).

        Args:
            topic: Topic name.
            msgtype: Type as ``pkg/msg/Name``, known to the typestore.
            qos: Offered QoS stored in the bag; default that of BAG_TOPICS, else DEFAULT_QOS.

        Raises:
            ValueError: Unknown type, or the topic was added with another type.

        """
        if (connection := self._connections.get(topic)) is not None:
            if connection.msgtype != msgtype:
                msg = f'msgtype: {topic} is recorded as {connection.msgtype}, not {msgtype}'
                raise ValueError(msg)
            return connection
        if msgtype not in self.typestore.types:
            msg = f'msgtype: {msgtype!r} is not a known type (eha_msgs or ROS 2 Jazzy)'
            raise ValueError(msg)
        if qos is None:
            spec = BAG_TOPICS.get(topic)
            qos = spec.qos if spec is not None else DEFAULT_QOS
        connection = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=[qos]
        )
        self._connections[topic] = connection
        self.counts[topic] = 0
        self._write_sidecar()
        return connection

    def write(self, topic: str, timestamp_ns: int, message: object) -> None:
        """Write one message: CDR bytes (e.g. from a raw subscription) or a message object.

        Raises:
            ValueError: The topic was not added.

        """
        connection = self._connections.get(topic)
        if connection is None:
            msg = f'topic: {topic} was not added (add_topic first)'
            raise ValueError(msg)
        if not isinstance(message, bytes | bytearray | memoryview):
            message = self.typestore.serialize_cdr(message, connection.msgtype)
        self._write(connection, timestamp_ns, message)

    def _write(self, connection: Connection, timestamp_ns: int, data: bytes | memoryview) -> None:
        if self.error is not None:
            raise self._closed_error()
        try:
            self._writer.write(connection, timestamp_ns, data)
        except OSError as exc:
            self._fail(exc)
        self.counts[connection.topic] += 1
        if not self._pending:
            self._pending_first_ns = timestamp_ns
        self._pending += 1
        if timestamp_ns - self._pending_first_ns >= self._period_ns:
            self.flush()
        else:
            self.flush_if_due()

    def write_columns(
        self,
        topic: str,
        msgtype: str,
        timestamps: np.ndarray | Sequence[int],
        columns: Mapping[str, object],
        qos: Qos | None = None,
    ) -> int:
        """Write one message per timestamp built from columns; return the count.

        Args:
            topic: Topic name (added when new).
            msgtype: Message type; every field outside arrays/sequences needs a column.
            timestamps: Log times [ns], integer array.
            columns: Arrays (one value per timestamp) or scalars (same for all), keyed by
                dotted field path (``position``, ``header.frame_id``); ``header.stamp.sec``
                and ``header.stamp.nanosec`` default to the timestamps.
            qos: Offered QoS when the topic is new (see add_topic).

        Raises:
            ValueError: Missing, unknown or mistyped columns, or length mismatch.

        """
        times = np.asarray(timestamps)
        if times.ndim != 1 or times.dtype.kind not in 'iu':
            msg = f'timestamps: need a 1-D integer array of ns, got {times.dtype} {times.shape}'
            raise ValueError(msg)
        connection = self.add_topic(topic, msgtype, qos)
        fields = dict(leaf_fields(self.typestore, msgtype))
        columns = dict(columns)
        if 'header.stamp.sec' in fields and 'header.stamp.sec' not in columns:
            columns['header.stamp.sec'], columns['header.stamp.nanosec'] = np.divmod(
                times.astype(np.int64), 1_000_000_000
            )
        if missing := sorted(set(fields) - set(columns)):
            msg = f'columns: {msgtype} needs {", ".join(missing)}'
            raise ValueError(msg)
        if unknown := sorted(set(columns) - set(fields)):
            msg = f'columns: {msgtype} has no field {", ".join(unknown)}'
            raise ValueError(msg)
        messages = _build_messages(self.typestore, msgtype, columns, len(times))
        serialize = self.typestore.serialize_cdr
        for timestamp, message in zip(times.tolist(), messages, strict=True):
            self._write(connection, timestamp, serialize(message, msgtype))
        return len(times)

    def flush(self) -> None:
        """Put every message written so far into a complete chunk on disk (flushed, fsynced).

        Raises:
            BagWriteError: The storage refused the chunk; the bag is closed with every
                message of the flushes before.

        """
        if self.error is not None:
            raise self._closed_error()
        if self._pending:
            try:
                _close_chunk_and_sync(self._writer)
            except OSError as exc:
                self._fail(exc)
            self._pending = 0
        self._checkpoint = _Checkpoint.take(self._writer)
        self._flushed_counts = dict(self.counts)
        self._last_flush = time.monotonic()

    def flush_if_due(self) -> None:
        """Flush when ``flush_period`` of wall time has passed since the last flush."""
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def close(self) -> None:
        """Write the MCAP summary and footer and metadata.yaml (with custom_data).

        Raises:
            BagWriteError: The storage refused the last chunk or the summary; the bag is
                closed with every message of the flushes before where there is room.

        """
        if self._writer.storage is None:
            return
        try:
            self._close_writer()
        except OSError as exc:
            self._fail(exc)
        self._lock.close()

    def _close_writer(self) -> None:
        for key, value in _custom_data(self.metadata).items():
            self._writer.set_custom_data(key, value)
        self._writer.close()

    def _fail(self, error: OSError) -> NoReturn:
        """Cut the bag back to its last flush, close it and raise BagWriteError."""
        self.error = self.error or error
        if self._checkpoint is None:  # nothing flushed yet: there is no bag to keep
            self._writer.abort()
            self._lock.close()
            msg = f'bag {self.path} could not be written: {error}; it is incomplete'
            raise BagWriteError(msg, error) from None
        _rewind(self._writer, self._checkpoint)
        self.counts = {topic: self._flushed_counts.get(topic, 0) for topic in self.counts}
        try:
            self._close_writer()
        except OSError:  # no room for the summary either: the file ends at the last flush
            if self._writer.storage is not None:
                _rewind(self._writer, self._checkpoint)
                self._writer.abort()
        finally:
            self._lock.close()
        raise self._closed_error() from None

    def _closed_error(self) -> BagWriteError:
        assert self.error is not None
        kept = sum(self.counts.values())
        state = (f'closed with the {kept} messages flushed before'
                 if (self.path / 'metadata.yaml').exists()
                 else f'left with the {kept} messages flushed before, without its summary '
                      f'(eha_bag recover {self.path})')
        return BagWriteError(
            f'bag {self.path} could not be written: {self.error}; {state}', self.error)

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class _PrefixReader(io.RawIOBase):
    """Raw reader of the first ``end`` bytes of a binary file."""

    def __init__(self, stream: io.BufferedReader, end: int) -> None:
        self._stream = stream
        self._end = end

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: bytearray | memoryview) -> int:
        size = min(len(buffer), self._end - self._stream.tell())
        if size <= 0:
            return 0
        return self._stream.readinto(memoryview(buffer)[:size])


def complete_length(mcap_path: Path | str) -> int:
    """Return the length of an MCAP file's prefix made of complete records [bytes].

    A killed writer leaves the file ending in the middle of a record (or with no footer):
    everything after the last record that fits in the file is ignored.

    Raises:
        ValueError: The file does not start with the MCAP magic.

    """
    with Path(mcap_path).open('rb') as stream:
        size = os.fstat(stream.fileno()).st_size
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            msg = f'mcap_path: {mcap_path} is not an MCAP file (bad magic)'
            raise ValueError(msg)
        end = len(MCAP_MAGIC)
        while end + _RECORD_PREFIX.size <= size:
            stream.seek(end)
            opcode, length = _RECORD_PREFIX.unpack(stream.read(_RECORD_PREFIX.size))
            record_end = end + _RECORD_PREFIX.size + length
            if opcode == 0 or record_end > size:
                break
            end = record_end
            if opcode == _MCAP_FOOTER_OPCODE:
                end = min(size, end + len(MCAP_MAGIC))
                break
    return end


def complete_records(mcap_path: Path | str) -> Iterator[McapRecord]:
    """Yield the records of the complete prefix of an MCAP file, chunks broken up.

    Reads with the ``mcap`` library's streaming reader, so a file without summary and
    footer (a killed writer) reads up to its last complete chunk.
    """
    end = complete_length(mcap_path)
    with Path(mcap_path).open('rb') as stream:
        reader = StreamReader(_PrefixReader(stream, end))
        try:
            yield from reader.records
        except EndOfFile:
            return


@dataclass(frozen=True)
class RecoveryReport:
    """What recover_bag kept of a killed recording.

    Attributes:
        path: Bag directory, now complete.
        message_counts: Messages kept per topic.
        bytes_kept: Length of the damaged MCAP's complete prefix.
        bytes_discarded: Bytes after it (the chunk being written at the kill).
        end_time_ns: Log time of the last message kept, None when none.

    """

    path: Path
    message_counts: dict[str, int]
    bytes_kept: int
    bytes_discarded: int
    end_time_ns: int | None

    @property
    def message_count(self) -> int:
        """Messages kept in total."""
        return sum(self.message_counts.values())


def _read_sidecar(path: Path) -> dict:
    sidecar = path / SIDECAR_NAME
    if not sidecar.exists():
        return {}
    try:
        document = json.loads(sidecar.read_text(encoding='utf8'))
    except json.JSONDecodeError as exc:
        msg = f'{sidecar}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})'
        raise MalformedBagError(msg) from None
    if not isinstance(document, dict):
        msg = f'{sidecar}: not a recording description (a JSON object)'
        raise MalformedBagError(msg)
    return document


def _schema_definition(schema: Schema) -> tuple[str, str]:
    """Message definition and RIHS01 hash of an MCAP ``ros2msg`` schema."""
    typestore = get_typestore(Stores.EMPTY)
    typestore.register(get_types_from_msg(schema.data.decode(), schema.name))
    return schema.data.decode(), typestore.hash_rihs01(schema.name)


def _take_source(path: Path) -> tuple[Path, io.BufferedReader]:
    """Return the damaged MCAP to recover from, renamed ``*.damaged``, and its locked file.

    The MCAP is found whatever the directory is called now; a ``*.damaged`` file left by an
    interrupted recovery is the source again and every ``*.mcap`` beside it a partial output.
    """
    damaged_files = sorted(path.glob('*.mcap.damaged'))
    mcaps = bag_mcaps(path)
    if len(damaged_files) > 1 or (not damaged_files and len(mcaps) > 1):
        names = ', '.join(x.name for x in damaged_files or mcaps)
        msg = f'{path} holds several MCAP files ({names}); a recorder writes one'
        raise BagError(msg)
    source = damaged_files[0] if damaged_files else mcaps[0] if mcaps else None
    if source is None:
        msg = f'{path} has no MCAP file (*.mcap) to recover'
        raise BagError(msg)
    lock = source.open('rb')
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        msg = (f'{path} is being written (its recorder, or another recovery, holds '
               f'{source.name}); stop the recorder first, a live bag is never recovered')
        raise BagInUseError(msg) from None
    if damaged_files:
        for partial in mcaps:
            partial.unlink()
        return source, lock
    damaged = source.with_name(source.name + '.damaged')
    source.replace(damaged)
    return damaged, lock


def recover_bag(path: Path | str) -> RecoveryReport:
    """Rewrite a killed recording into a complete bag in place.

    Keeps every message of the damaged MCAP's complete chunks, topics and metadata from the
    sidecar (topics without a surviving message included), and writes a new MCAP with
    summary and footer plus metadata.yaml. The damaged file is kept as
    ``<name>.mcap.damaged`` until the new bag is complete; running again after an interrupted
    recovery starts over from it. The new MCAP is named after the directory (as rosbag2
    names it), so a renamed bag is recovered under its new name.

    Raises:
        ValueError: The bag is already complete, or its MCAP file is not MCAP.
        BagInUseError: A recorder or another recovery is writing the bag.
        BagError: No MCAP file, or several, in the bag directory.

    """
    path = Path(path)
    if not path.is_dir():
        msg = f'{path} is not a bag directory'
        raise BagError(msg)
    if (path / 'metadata.yaml').exists():
        msg = f'path: {path} has metadata.yaml, it is complete; nothing to recover'
        raise ValueError(msg)
    damaged, lock = _take_source(path)
    with lock:
        return _recover_from(path, damaged)


def _recover_from(path: Path, damaged: Path) -> RecoveryReport:
    mcap_path = path / f'{path.name}.mcap'
    staging = path / path.name
    if staging.exists():
        for child in staging.iterdir():
            child.unlink()
        staging.rmdir()

    sidecar = _read_sidecar(path)
    metadata: dict[str, object] = dict(sidecar.get('metadata', {}))
    typestore = eha_typestore()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    connections: dict[int, Connection] = {}
    counts: dict[str, int] = {}
    end_time_ns = -1
    writer = Writer(staging, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        for record in complete_records(damaged):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                if (connection := connections.get(record.channel_id)) is None:
                    channel = channels[record.channel_id]
                    msgdef, rihs01 = _schema_definition(schemas[channel.schema_id])
                    qos = parse_qos(channel.metadata.get('offered_qos_profiles', ''))
                    connection = writer.add_connection(
                        channel.topic, schemas[channel.schema_id].name, msgdef=msgdef,
                        rihs01=rihs01, serialization_format=channel.message_encoding,
                        offered_qos_profiles=qos,
                    )
                    connections[record.channel_id] = connection
                    counts[channel.topic] = 0
                writer.write(connection, record.log_time, record.data)
                counts[connection.topic] += 1
                end_time_ns = max(end_time_ns, record.log_time)
                if connection.topic == METADATA_TOPIC and not metadata:
                    string = typestore.deserialize_cdr(record.data, 'std_msgs/msg/String')
                    metadata = json.loads(string.data)
        for topic in sidecar.get('topics', []):
            if topic['name'] not in counts:
                writer.add_connection(
                    topic['name'], topic['type'], typestore=typestore,
                    offered_qos_profiles=parse_qos(topic['offered_qos_profiles']),
                )
                counts[topic['name']] = 0
        kept = complete_length(damaged)
        discarded = damaged.stat().st_size - kept
        for key, value in _custom_data(metadata).items():
            writer.set_custom_data(key, value)
        writer.set_custom_data('eha_recovery', json.dumps({
            'from': damaged.name, 'messages_kept': sum(counts.values()),
            'bytes_kept': kept, 'bytes_discarded': discarded,
        }, sort_keys=True))
        writer.close()
    except BaseException:
        writer.abort()
        raise
    (staging / mcap_path.name).replace(mcap_path)
    (staging / 'metadata.yaml').replace(path / 'metadata.yaml')
    staging.rmdir()
    damaged.unlink()
    return RecoveryReport(path, counts, kept, discarded, end_time_ns if end_time_ns >= 0 else None)


def _incomplete_message(path: Path) -> str:
    """Why a bag without metadata.yaml cannot be read, and what to do (true either way)."""
    if bag_in_use(path):
        return (f'{path} has no metadata.yaml: its recorder is still writing it; it is '
                f'complete when the recorder stops')
    return (f'{path} has no metadata.yaml: its recorder was killed; recover it with: '
            f'eha_bag recover {path}')


class _BagInformation(NamedTuple):
    files: list[str]
    message_count: int
    start_ns: int
    duration_ns: int
    topics: list[TopicSummary]
    custom_data: dict[str, str]
    ros_distro: str


def _bag_information(path: Path) -> _BagInformation:
    """Read and check metadata.yaml of a complete bag.

    Raises:
        MalformedBagError: It is not YAML or lacks a field rosbag2 writes.

    """
    metapath = path / 'metadata.yaml'
    try:
        document = yaml.safe_load(metapath.read_text(encoding='utf8'))
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'line {mark.line + 1}, column {mark.column + 1}: ' if mark else ''
        problem = getattr(exc, 'problem', None) or type(exc).__name__
        msg = f'{metapath} is not valid YAML ({where}{problem})'
        raise MalformedBagError(msg) from None
    try:
        info = document['rosbag2_bagfile_information']
        topics = [
            TopicSummary(
                str(x['topic_metadata']['name']), str(x['topic_metadata']['type']),
                int(x['message_count']), str(x['topic_metadata']['serialization_format']),
            )
            for x in info['topics_with_message_count']
        ]
        return _BagInformation(
            [Path(x).name for x in info['relative_file_paths']], int(info['message_count']),
            int(info['starting_time']['nanoseconds_since_epoch']),
            int(info['duration']['nanoseconds']), topics, dict(info.get('custom_data') or {}),
            str(info.get('ros_distro', '')))
    except KeyError as exc:
        msg = f'{metapath}: not rosbag2 bag metadata (no {exc.args[0]!r})'
        raise MalformedBagError(msg) from None
    except (TypeError, ValueError, AttributeError) as exc:
        msg = f'{metapath}: not rosbag2 bag metadata ({exc})'
        raise MalformedBagError(msg) from None


def open_bag(path: Path | str) -> AnyReader:
    """Return a rosbags AnyReader of a complete bag (use it as a context manager).

    Raises:
        IncompleteBagError: The bag has no metadata.yaml (recover it first).
        MalformedBagError: Its metadata.yaml is not rosbag2 bag metadata.

    """
    path = Path(path)
    if path.is_dir():
        if not (path / 'metadata.yaml').exists():
            raise IncompleteBagError(_incomplete_message(path))
        _bag_information(path)
    return AnyReader([path], default_typestore=eha_typestore())


def _connections(reader: AnyReader, topic: str) -> list[Connection]:
    connections = [x for x in reader.connections if x.topic == topic]
    if not connections:
        msg = f'topic: {topic} not in the bag (topics: {", ".join(sorted(reader.topics))})'
        raise ValueError(msg)
    return connections


def read_topic(path: Path | str, topic: str) -> list[tuple[int, object]]:
    """Return (log time [ns], message) of every message on ``topic``, in time order."""
    with open_bag(path) as reader:
        return [
            (timestamp, reader.deserialize(data, connection.msgtype))
            for connection, timestamp, data in reader.messages(_connections(reader, topic))
        ]


def topic_arrays(
    path: Path | str, topic: str, fields: Sequence[str]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Return log times [ns] and one array per dotted field path of a topic's messages."""
    return topics_arrays(path, {topic: fields})[topic]


def topics_arrays(
    path: Path | str, fields_by_topic: Mapping[str, Sequence[str]]
) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """Return :func:`topic_arrays` of several topics, read in one pass over the bag."""
    getters = {topic: {name: attrgetter(name) for name in fields}
               for topic, fields in fields_by_topic.items()}
    times: dict[str, list[int]] = {topic: [] for topic in fields_by_topic}
    values: dict[str, dict[str, list]] = {
        topic: {name: [] for name in fields} for topic, fields in fields_by_topic.items()}
    with open_bag(path) as reader:
        connections = [c for topic in fields_by_topic for c in _connections(reader, topic)]
        for connection, timestamp, data in reader.messages(connections):
            message = reader.deserialize(data, connection.msgtype)
            topic = connection.topic
            times[topic].append(timestamp)
            for name, getter in getters[topic].items():
                try:
                    values[topic][name].append(getter(message))
                except AttributeError:
                    msg = f'fields: {connection.msgtype} has no field {name}'
                    raise ValueError(msg) from None
    return {topic: (np.asarray(times[topic], dtype=np.int64),
                    {k: np.asarray(v) for k, v in values[topic].items()})
            for topic in fields_by_topic}


def recorded_references(reader: AnyReader) -> Iterator[tuple[int, float]]:
    """Yield (log time [ns], reference [m]) of the /eha/controller/state messages of a bag."""
    connections = _connections(reader, STATE_TOPIC)
    for connection, timestamp, data in reader.messages(connections):
        yield timestamp, reader.deserialize(data, connection.msgtype).reference


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag."""

    name: str
    msgtype: str
    message_count: int
    serialization_format: str


@dataclass(frozen=True)
class BagSummary:
    """What ``eha_bag info`` shows of a bag.

    Attributes:
        path: Bag directory.
        complete: It has metadata.yaml; False for a killed (or running) recording, whose
            counts are those of its complete chunks.
        in_use: A recorder is writing it now (it holds the MCAP file's lock).
        files: Storage files.
        size_bytes: Total size of the storage files.
        start_ns: Log time of the first message, None when empty.
        end_ns: Log time of the last message, None when empty.
        message_count: Messages in total.
        topics: Topics with counts.
        metadata: Run metadata (custom_data values JSON-decoded).
        ros_distro: metadata.yaml ros_distro, empty when incomplete.

    """

    path: Path
    complete: bool
    files: list[str]
    size_bytes: int
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: list[TopicSummary]
    metadata: dict[str, object] = field(default_factory=dict)
    ros_distro: str = ''
    in_use: bool = False


def _decode(value: str) -> object:
    try:
        return json.loads(value)
    except json.JSONDecodeError:
        return value


def bag_summary(path: Path | str) -> BagSummary:
    """Summarise a bag from its metadata.yaml, or a killed one from its complete chunks."""
    path = Path(path)
    if not path.is_dir():
        msg = f'{path} is not a bag directory'
        raise BagError(msg)
    if (path / 'metadata.yaml').exists():
        info = _bag_information(path)
        count, start = info.message_count, info.start_ns
        return BagSummary(
            path, True, info.files, sum((path / x).stat().st_size for x in info.files),
            start if count else None, start + info.duration_ns if count else None,
            count, info.topics, {k: _decode(v) for k, v in info.custom_data.items()},
            info.ros_distro,
        )
    mcaps = bag_mcaps(path) or sorted(path.glob('*.mcap.damaged'))
    if not mcaps:
        msg = f'{path} has neither metadata.yaml nor an MCAP file: not a bag'
        raise BagError(msg)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, str]] = {}
    counts: dict[int, int] = {}
    times: list[int] = []
    for record in complete_records(mcaps[0]):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels[record.id] = (record.topic, schemas.get(record.schema_id, ''),
                                   record.message_encoding)
        elif isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            times.append(record.log_time)
    sidecar = _read_sidecar(path)
    topics = [TopicSummary(t, m, counts.get(cid, 0), e) for cid, (t, m, e) in channels.items()]
    seen = {x.name for x in topics}
    topics += [
        TopicSummary(x['name'], x['type'], 0, 'cdr')
        for x in sidecar.get('topics', []) if x['name'] not in seen
    ]
    return BagSummary(
        path, False, [mcaps[0].name], mcaps[0].stat().st_size, min(times, default=None),
        max(times, default=None), len(times), topics, dict(sidecar.get('metadata', {})),
        in_use=bag_in_use(path),
    )


__all__ = [
    'BAG_TOPICS',
    'DEFAULT_QOS',
    'SIDECAR_NAME',
    'BagError',
    'BagInUseError',
    'BagRecorder',
    'BagWriteError',
    'BagSummary',
    'IncompleteBagError',
    'MalformedBagError',
    'RecoveryReport',
    'TopicSpec',
    'TopicSummary',
    'bag_in_use',
    'bag_mcaps',
    'bag_qos',
    'bag_summary',
    'complete_length',
    'complete_records',
    'eha_typestore',
    'leaf_fields',
    'node_qos',
    'open_bag',
    'read_topic',
    'recorded_references',
    'recover_bag',
    'software_version',
    'topic_arrays',
    'topics_arrays',
]
