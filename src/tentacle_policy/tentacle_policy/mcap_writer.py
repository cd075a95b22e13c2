"""MCAP files written as rosbag2 writes them, plus a writer thread that keeps callbacks fast.

:class:`BagWriter` writes one file: profile ``ros2``, one ``ros2msg`` schema per type
(named ``pkg/msg/Type``, nested types included, see :mod:`tentacle_policy.ros2msg`), one
``cdr`` channel per topic with rosbag2_storage_mcap's channel metadata
(``offered_qos_profiles`` and ``topic_type_hash``, the type's RIHS01 hash), zstd
compressed chunks with message indexes, metadata records, and the summary at close.
The bag directory around such a file (metadata.yaml) is :mod:`tentacle_policy.bag_dir`.
Chunks are closed and the file flushed at least every ``flush_period`` s (on the next
write or :meth:`BagWriter.flush_if_due`), so a killed writer leaves every complete chunk
readable by a scanning reader (the MCAP spec's recovery path).

:class:`QueuedBagWriter` owns a BagWriter in a thread: the producer only enqueues the
message bytes, the thread does compression and I/O. Memory is bounded; past the bound
messages are dropped, counted per channel and reported (never silently).

:func:`recover` turns the file of a killed writer (no summary, maybe a torn last record)
into a finished one: readers that need the footer, such as rosbags, reject the original.

No ROS imports: this module is tested on its own.
"""
from __future__ import annotations

import collections
import io
import json
import os
import queue
import struct
import threading
import time
from pathlib import Path
from typing import Callable

from mcap.exceptions import EndOfFile
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from tentacle_interfaces.contract import QoS
from tentacle_model.checks import check_number
from tentacle_policy import ros2msg

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "tentacle_policy.recorder/0.1.0"

# rosbag2's spelling of "no deadline / lifespan / lease" (metadata version 9, Jazzy).
_INFINITE = "\n    sec: 9223372036\n    nsec: 854775807"


def offered_qos_yaml(qos: QoS) -> str:
    """A contract QoS as rosbag2's ``offered_qos_profiles`` YAML (one publisher profile)."""
    return (f"- history: keep_last\n  depth: {qos.depth}\n"
            f"  reliability: {'reliable' if qos.reliable else 'best_effort'}\n"
            f"  durability: {'transient_local' if qos.latched else 'volatile'}\n"
            f"  deadline:{_INFINITE}\n  lifespan:{_INFINITE}\n  liveliness: automatic\n"
            f"  liveliness_lease_duration:{_INFINITE}\n  avoid_ros_namespace_conventions: false\n")


def type_hash(type_name: str, find_msg_file=None) -> str:
    """The RIHS01 type hash of ``pkg/msg/Type`` (``RIHS01_<64 hex>``), as rosbag2 records it.

    Read from the type description rosidl installs beside the .msg file
    (``share/<pkg>/msg/<Type>.json``, key ``type_hashes``), so it is the hash the
    publishers' own type support announces. Raises ros2msg.DefinitionError when absent.
    """
    package, name = ros2msg.split_type(type_name)
    full = f"{package}/msg/{name}"
    path = (find_msg_file or ros2msg._ament_msg_file)(package, name).with_suffix(".json")
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        return next(h["hash_string"] for h in hashes if h["type_name"] == full)
    except (OSError, ValueError, KeyError, TypeError, StopIteration):
        raise ros2msg.DefinitionError(f"type {full}: no type hash in {path} (rosidl's type description "
                                      "of the installed interface package)") from None


class BagWriter:
    """One MCAP file in rosbag2's layout (see module doc). Not thread-safe: one thread owns it.

    Parameters
    ----------
    path : the .mcap file to create; it must not exist (a recording is never overwritten).
    chunk_size : bytes of uncompressed records after which a chunk is closed early.
    flush_period : s, the longest a message waits in an open chunk (on the next write).
    find_msg_file : how .msg files are found (default: the ament index).
    """

    def __init__(self, path: str | Path, *, chunk_size: int = 1 << 20, flush_period: float = 1.0,
                 find_msg_file=None):
        check_number("chunk_size", chunk_size, int, minimum=1, unit="bytes")
        check_number("flush_period", flush_period, positive=True, unit="s")
        self.path = Path(path)
        self._find = find_msg_file or ros2msg._ament_msg_file
        self._stream = open(self.path, "xb")  # "x": fail rather than overwrite a recording
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._stream.flush()  # a recorder killed at once still leaves a valid (empty) MCAP start
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.message_counts: collections.Counter[int] = collections.Counter()
        # channel -> (topic, type, offered_qos_profiles YAML, type hash): what metadata.yaml lists
        self.topics: dict[int, tuple[str, str, str, str]] = {}
        self.first_log_time: int | None = None  # ns, the earliest / latest message log_time
        self.last_log_time: int | None = None
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self.closed = False

    def add_topic(self, topic: str, type_name: str, qos: QoS) -> int:
        """Register a channel for ``topic`` (its full name) of type ``pkg/msg/Type``; its id.

        Raises ros2msg.DefinitionError when the type's .msg or .json files are not installed.
        """
        if topic in self._channels:
            raise ValueError(f"topic {topic!r}: already has a channel")
        package, name = ros2msg.split_type(type_name)
        schema_name = f"{package}/msg/{name}"
        if schema_name not in self._schemas:
            text = ros2msg.message_definition(schema_name, self._find)
            self._schemas[schema_name] = self._writer.register_schema(
                schema_name, SCHEMA_ENCODING, text.encode("utf-8"))
        qos_yaml, hash_ = offered_qos_yaml(qos), type_hash(schema_name, self._find)
        channel = self._writer.register_channel(
            topic, MESSAGE_ENCODING, self._schemas[schema_name],
            metadata={"offered_qos_profiles": qos_yaml, "topic_type_hash": hash_})
        self._channels[topic] = channel
        self._sequence[channel] = 0
        self.topics[channel] = (topic, schema_name, qos_yaml, hash_)
        return channel

    def write(self, channel: int, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        """Add one message: CDR bytes as received, times in ns since the epoch.

        ``publish_time`` defaults to ``log_time`` (the MCAP rule when it is unknown). The
        channel's sequence counter numbers its messages 1, 2, ...
        """
        self._sequence[channel] += 1
        self._writer.add_message(channel, log_time=log_time, data=data,
                                 publish_time=log_time if publish_time is None else publish_time,
                                 sequence=self._sequence[channel])
        self.message_counts[channel] += 1
        if self.first_log_time is None or log_time < self.first_log_time:
            self.first_log_time = log_time
        if self.last_log_time is None or log_time > self.last_log_time:
            self.last_log_time = log_time
        self.flush_if_due()

    def add_metadata(self, name: str, data: dict) -> None:
        """A metadata record (written at once, outside chunks); values must be strings."""
        bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise TypeError(f"metadata {name!r}: keys and values must be str, not for {bad}")
        self._writer.add_metadata(name, dict(data))
        self._stream.flush()

    def seconds_to_flush(self) -> float:
        """s until the open chunk is ``flush_period`` old (<= 0: due now)."""
        return self.flush_period - (time.monotonic() - self._last_flush)

    def flush_if_due(self) -> bool:
        """Close the open chunk if it is ``flush_period`` old; whether it did."""
        if self.seconds_to_flush() <= 0:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (a killed process keeps it)."""
        self._writer.flush()  # public in mcap 1.6: finishes the open chunk, flushes the stream
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the last chunk, the summary (schemas, channels, statistics, indexes), the footer."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
        finally:
            self._stream.close()


class QueuedBagWriter:
    """A :class:`BagWriter` driven by its own thread; :meth:`put` is cheap and never blocks.

    Parameters
    ----------
    bag : the writer this thread owns from now on.
    max_queue_bytes : bytes of message data allowed to wait; beyond, messages are dropped
        (counted in ``dropped`` per channel, and ``warn`` is called, at most once a second).
    warn : called with a message for a human (the node's logger).
    """

    _STOP = object()

    def __init__(self, bag: BagWriter, max_queue_bytes: int = 256 << 20,
                 warn: Callable[[str], None] = print):
        check_number("max_queue_bytes", max_queue_bytes, int, minimum=1, unit="bytes")
        self.bag = bag
        self.max_queue_bytes = max_queue_bytes
        self.warn = warn
        self.dropped: collections.Counter[int] = collections.Counter()
        self.error: BaseException | None = None
        self.peak_queue_bytes = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        # One writer per counter (producer / writer thread), so no lock is needed.
        self._bytes_in = 0
        self._bytes_out = 0
        self._last_warning = 0.0
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def put(self, channel: int, data: bytes, log_time: int, publish_time: int | None = None) -> bool:
        """Queue one message for writing (one producer thread); False if it was dropped."""
        waiting = self._bytes_in - self._bytes_out
        if waiting > self.peak_queue_bytes:
            self.peak_queue_bytes = waiting
        if self.error is not None or waiting + len(data) > self.max_queue_bytes:
            self.dropped[channel] += 1
            now = time.monotonic()
            if now - self._last_warning >= 1.0:
                self._last_warning = now
                why = f"the writer failed: {self.error!r}" if self.error is not None else \
                    f"{waiting} bytes are waiting to be written (max_queue_bytes {self.max_queue_bytes})"
                self.warn(f"DROPPING messages, {sum(self.dropped.values())} so far: {why}")
            return False
        self._bytes_in += len(data)
        self._queue.put((channel, data, log_time, publish_time))
        return True

    def put_metadata(self, name: str, data: dict) -> None:
        """Queue a metadata record, written in order with the messages."""
        self._queue.put((name, data))

    def close(self, timeout: float | None = None) -> None:
        """Write what is queued, finish the file, stop the thread; re-raises a writer error."""
        self._queue.put(self._STOP)
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError(f"writer thread still busy after {timeout} s: {self.bag.path} unfinished")
        if self.error is not None:
            raise self.error

    def _run(self) -> None:
        bag, q = self.bag, self._queue
        try:
            while True:
                try:
                    item = q.get(timeout=max(bag.seconds_to_flush(), 0.0))
                except queue.Empty:
                    bag.flush_if_due()
                    continue
                if item is self._STOP:
                    break
                if len(item) == 4:
                    bag.write(*item)
                    self._bytes_out += len(item[1])
                else:
                    bag.add_metadata(*item)
        except BaseException as exc:  # disk full, ...: report through put()/close()
            self.error = exc
            self.warn(f"writing {bag.path} failed: {exc!r}")
        finally:
            try:
                bag.close()
            except BaseException as exc:
                self.error = self.error or exc


MAGIC = b"\x89MCAP0\r\n"


def complete_length(stream) -> int:
    """Bytes of ``stream`` (an MCAP file) up to the end of its last complete record."""
    stream.seek(0)
    if stream.read(8) != MAGIC:
        raise ValueError("not an MCAP file (bad magic)")
    size = stream.seek(0, io.SEEK_END)
    end = 8
    while end + 9 <= size:
        stream.seek(end)
        _, length = struct.unpack("<BQ", stream.read(9))
        if end + 9 + length > size:
            break
        end += 9 + length
    return end


class _Prefix(io.RawIOBase):
    """The first ``length`` bytes of a file, as a stream."""

    def __init__(self, stream, length: int):
        self._stream, self._left = stream, length
        stream.seek(0)

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        data = self._stream.read(min(len(buffer), self._left))
        self._left -= len(data)
        buffer[:len(data)] = data
        return len(data)


def recover(src: str | Path, dst: str | Path) -> int:
    """Copy every complete record of the recording ``src`` into a finished MCAP file ``dst``.

    For the file of a killed recorder: its complete chunks (closed at least every
    flush_period) hold the messages; a torn last record is left out. Schemas, channels,
    messages (times, sequence numbers, bytes) and metadata are kept; a finished file is
    copied whole. Returns the number of messages copied. Raises on a corrupt chunk (CRC);
    ``dst`` is never overwritten (FileExistsError) and is removed again when copying fails.
    """
    with open(src, "rb") as fh:
        out_stream = open(dst, "xb")
        try:
            with out_stream:
                return _copy_complete_records(src, fh, out_stream)
        except BaseException:
            Path(dst).unlink(missing_ok=True)  # ours ("x" above): no half-written copy is left
            raise


def _copy_complete_records(src, fh, out_stream) -> int:
    """:func:`recover`'s copy from the open file ``fh`` to ``out_stream``."""
    records = StreamReader(_Prefix(fh, complete_length(fh)), skip_magic=False, validate_crcs=True)
    out = Writer(out_stream, compression=CompressionType.ZSTD)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    count, started = 0, False
    try:
        for record in records.records:
            if isinstance(record, Header):
                out.start(profile=record.profile, library=record.library)
                started = True
            elif isinstance(record, Schema) and record.id not in schemas:
                schemas[record.id] = out.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel) and record.id not in channels:
                channels[record.id] = out.register_channel(
                    record.topic, record.message_encoding, schemas.get(record.schema_id, 0),
                    record.metadata)
            elif isinstance(record, Message):
                out.add_message(channels[record.channel_id], log_time=record.log_time,
                                data=record.data, publish_time=record.publish_time,
                                sequence=record.sequence)
                count += 1
            elif isinstance(record, Metadata):
                out.add_metadata(record.name, record.metadata)
            elif isinstance(record, (DataEnd, Footer)):
                break  # the summary that follows repeats what was copied
    except EndOfFile:
        pass  # the end of the complete records
    if not started:
        raise ValueError(f"{src}: no complete MCAP header record, nothing to recover")
    out.finish()
    return count
