"""``ros2 run tentacle_policy recorder``: the contract's topics to a rosbag2 bag (MCAP storage).

The bag is what Jazzy's ``ros2 bag record -s mcap -o <output_dir>/<bag_name> <topics>``
writes: a directory ``<bag_name>/`` with ``<bag_name>_0.mcap`` and, once the recording is
finished, ``metadata.yaml`` (:mod:`tentacle_policy.bag_dir`).

Subscribes raw (the exact wire bytes, never re-serialized) to each topic with its
contract reliability and durability, so the latched ``design`` and ``goal`` arrive even
when published before the recorder started. The reader-side history is deeper than the
contract's (``queue_depth``, default 1000 = 1 s at 1 kHz): a reliable KEEP_LAST reader
that falls behind by more than its depth loses messages, and Python can stall for a few
ms. Callbacks only time-stamp and queue; a writer thread compresses and writes
(:class:`tentacle_policy.mcap_writer.QueuedBagWriter`).

Parameters
----------
topics : string[], default contract.RECORDED_BY_DEFAULT
    Contract topic names; relative names resolve in the node's namespace.
output_dir : string, default ``bags`` (relative to the working directory): where the bag
    directory is created.
bag_name : string, default ``tentacle_<UTC YYYYmmddTHHMMSS>Z``: the bag directory's name
    (letters, digits, ``_.+-``; never overwritten: an error for a given name, ``_2``, ``_3``
    ... for the default).
flush_period : double, s, default 1.0: the longest a message waits before it is on disk
    (so a killed recorder loses at most about that much).
queue_depth : int, default 1000: DDS reader history per topic.
max_queue_mb : double, default 256: message data allowed to wait for the writer thread;
    beyond it messages are dropped with a warning (and counted in the ``recorder`` metadata).

Times: log_time = when the recorder took the message (system clock, ns since the epoch,
as rosbag2's receive time); publish_time = the ``header.stamp`` for types that start with
a Header (when non-zero), else log_time.
Metadata records: ``run`` at start, ``design`` for every design message received,
``recorder`` (counts, drops) at a clean stop; ``rosbag2`` (rosbag2's own, the bag's
metadata) at start and at a clean stop. SIGINT and SIGTERM finish the file and write
metadata.yaml; after SIGKILL ``recover`` mends the bag (:mod:`tentacle_policy.recover_cli`).

Stop: the signal is timed the moment it arrives (a thread reads Python's signal wake-up
fd). Messages the executor hands over after it are not recorded; those DDS had received
before it but not yet handed over are taken directly, with their DDS receive time as
log_time; then the file is finished. No waiting for a quiet moment, which never comes
under steady traffic.
"""
from __future__ import annotations

import datetime
import importlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import rclpy
import rclpy.serialization
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
import yaml

from tentacle_interfaces import contract
from tentacle_model.paths import user_output_dir
from tentacle_ros.convert import design_from_msg
from tentacle_ros.params import declare
from tentacle_policy import ros2msg
from tentacle_policy.bag_dir import BagDirWriter, check_bag_name, ros_distro
from tentacle_policy.mcap_writer import LIBRARY, QueuedBagWriter

DESIGN_TOPIC = "design"


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type`` (imports ``pkg.msg``)."""
    package, name = ros2msg.split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise ros2msg.DefinitionError(f"type {type_name}: no Python class {package}.msg.{name} "
                                      "(is the interface package built and installed?)") from None


def default_bag_name(now: datetime.datetime | None = None) -> str:
    now = now or datetime.datetime.now(datetime.timezone.utc)
    return now.strftime("tentacle_%Y%m%dT%H%M%SZ")


def git_commit(directory: Path) -> str:
    """HEAD of the git checkout ``directory`` is in (``+dirty`` if modified), or ''."""
    try:
        head = subprocess.run(["git", "-C", str(directory), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=5)
        if head.returncode != 0:
            return ""
        dirty = subprocess.run(["git", "-C", str(directory), "status", "--porcelain", "-uno"],
                               capture_output=True, text=True, timeout=5)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return ""


class Recorder(Node):
    def __init__(self):
        super().__init__("recorder")
        topics = declare(self, "topics", list(contract.RECORDED_BY_DEFAULT), (
            "contract topic names to record; relative names resolve in the node's namespace"))
        output_dir = declare(self, "output_dir", str(user_output_dir("bags")), "directory the bag is made in")
        bag_name = declare(self, "bag_name", "", "bag directory name ('' = a UTC time stamp name)")
        flush_period = declare(self, "flush_period", 1.0, "longest a message waits before it is on disk",
                               unit="s", positive=True)
        queue_depth = declare(self, "queue_depth", 1000, "DDS reader history per topic, messages", minimum=1)
        max_queue_mb = declare(self, "max_queue_mb", 256.0, "message data allowed to wait for the writer thread",
                               unit="MiB", positive=True)

        unknown = [t for t in topics if t not in contract.TOPICS]
        if not topics or unknown:
            raise ValueError(f"topics: must be a non-empty list of contract topics "
                             f"({', '.join(contract.TOPICS)}), got unknown {unknown or 'empty list'}")
        if len(set(topics)) != len(topics):
            raise ValueError(f"topics: each topic once, got {topics}")
        if bag_name:
            try:
                check_bag_name(bag_name)
            except ValueError as exc:
                raise ValueError(f"bag_name: {exc}") from None

        bag = self._open_bag(Path(output_dir), bag_name, flush_period)
        self.path = bag.directory.resolve()
        self.channels: dict[str, int] = {}
        self.received = 0
        self.stop_ns = None  # set once, when SIGINT/SIGTERM arrived: later messages are not recorded
        self.after_stop = 0  # messages received after it (not recorded)
        self._raw_subscriptions: dict[str, object] = {}
        self._on_message: dict[str, object] = {}
        self._last_log_time: dict[str, int] = {}
        classes = {}
        try:
            for name in topics:
                topic = contract.TOPICS[name]
                classes[name] = message_class(topic.type)
                self.channels[name] = bag.add_topic(self.resolve_topic_name(name), topic.type, topic.qos)
        except BaseException:
            bag.close()
            shutil.rmtree(self.path)  # ours, created above, nothing recorded
            raise
        self.writer = QueuedBagWriter(bag, max_queue_bytes=int(max_queue_mb * (1 << 20)),
                                      warn=self.get_logger().error)
        self._design_class = classes.get(DESIGN_TOPIC)
        self.writer.put_metadata("run", self._run_metadata(topics, flush_period, queue_depth))

        for name in topics:
            qos = contract.qos_profile(name)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(queue_depth, qos.depth),
                             reliability=qos.reliability, durability=qos.durability)
            with_header = ros2msg.starts_with_header(ros2msg.msg_text(contract.TOPICS[name].type))
            self._on_message[name] = self._callback(name, with_header)
            self._raw_subscriptions[name] = self.create_subscription(
                classes[name], name, self._on_message[name], qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(matched=self._matched_callback(name)))
        self.get_logger().info(f"recording {len(topics)} topics to {self.path}")

    @staticmethod
    def _open_bag(directory: Path, bag_name: str, flush_period: float) -> BagDirWriter:
        """A new bag ``directory/bag_name`` (default name: the UTC time, ``_2``, ... when taken)."""
        directory.mkdir(parents=True, exist_ok=True)
        if bag_name:
            try:
                return BagDirWriter(directory / bag_name, flush_period=flush_period)
            except FileExistsError:
                raise FileExistsError(f"bag_name: {directory / bag_name} exists; a recording is never "
                                      "overwritten") from None
        name, n = default_bag_name(), 1
        while True:
            try:  # mkdir decides: two recorders started in the same second get _2, _3, ...
                return BagDirWriter(directory / (name if n == 1 else f"{name}_{n}"), flush_period=flush_period)
            except FileExistsError:
                n += 1

    def _run_metadata(self, topics, flush_period, queue_depth) -> dict:
        now = time.time_ns()
        return {
            "start_time_ns": str(now),
            "start_time_utc": datetime.datetime.fromtimestamp(now / 1e9, datetime.timezone.utc).isoformat(),
            "node": self.get_fully_qualified_name(),
            "namespace": self.get_namespace(),
            "topics": ",".join(self.resolve_topic_name(t) for t in topics),
            "host": socket.gethostname(),
            "git_commit": git_commit(Path.cwd()),
            "ros_distro": ros_distro(),
            "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
            "recorder": LIBRARY,
            "flush_period_s": repr(flush_period),
            "queue_depth": str(queue_depth),
        }

    def _callback(self, name: str, with_header: bool):
        channel, put = self.channels[name], self.writer.put
        design = name == DESIGN_TOPIC
        last = self._last_log_time

        def on_message(data: bytes, log_time: int | None = None) -> None:
            if log_time is None:
                log_time = time.time_ns()
                if self.stop_ns is not None and log_time > self.stop_ns:
                    self.after_stop += 1  # taken after the stop signal: not part of the recording
                    return
            self.received += 1
            last[name] = log_time
            stamp = ros2msg.header_stamp_ns(data) if with_header else 0
            put(channel, data, log_time, stamp or log_time)
            if design:
                self._record_design(data, log_time)

        return on_message

    def _matched_callback(self, name: str):
        topic = self.resolve_topic_name(name)

        def on_matched(status) -> None:
            # Tools wait for this line: only now are the publisher's messages delivered here.
            self.get_logger().info(f"{topic}: {status.current_count} publisher(s) matched")

        return on_matched

    def _record_design(self, data: bytes, log_time: int) -> None:
        """A ``design`` metadata record: the design as a design file (TendonDesign.from_yaml)."""
        record = {"received_time_ns": str(log_time), "topic": self.resolve_topic_name(DESIGN_TOPIC)}
        try:
            msg = rclpy.serialization.deserialize_message(data, self._design_class)
            record.update(name=msg.name, digest=msg.digest)
            design = design_from_msg(msg)
        except Exception as exc:  # the message itself is in the bag anyway
            record["error"] = str(exc)
            self.get_logger().error(f"design: not a valid design ({exc}); recorded without its YAML")
        else:
            meta = {"name": msg.name, "digest": design.digest()}
            record["yaml"] = yaml.safe_dump({"meta": meta, **design.to_dict()}, sort_keys=False,
                                            default_flow_style=None)
            self.get_logger().info(f"design {msg.name!r} ({meta['digest'][:12]}) recorded")
        self.writer.put_metadata("design", record)

    def take_backlog(self, limit: float = 0.5) -> int:
        """After the stop: record what DDS received before ``stop_ns`` but had not handed over.

        Taken straight from each subscription (the executor no longer spins), with the DDS
        receive time as log_time (never before the channel's previous message, so the
        order stays); a message received after the stop ends that topic's backlog. At most
        ``limit`` s. Returns the number of messages recorded.
        """
        deadline = time.monotonic() + limit
        taken = 0
        for name, sub in self._raw_subscriptions.items():
            while time.monotonic() < deadline:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    break
                data, info = got
                received = int(info.get("received_timestamp") or 0)
                if not 0 < received <= self.stop_ns:  # after the stop (or no receive time):
                    self.after_stop += 1  # so is every later one of this topic
                    break
                self._on_message[name](data, max(received, self._last_log_time.get(name, 0)))
                taken += 1
        return taken

    def finish(self) -> bool:
        """Write what is queued, the summary and metadata.yaml, log the counts; False if writing failed."""
        dropped = {name: self.writer.dropped[c] for name, c in self.channels.items() if self.writer.dropped[c]}
        self.writer.put_metadata("recorder", {
            "stop_time_ns": str(time.time_ns()),
            "dropped": yaml.safe_dump(dropped, default_flow_style=True).strip(),
            "peak_queue_bytes": str(self.writer.peak_queue_bytes),
            "signal_time_ns": str(self.stop_ns or ""),
            "after_signal": str(self.after_stop),
        })
        try:
            self.writer.close()
        except Exception as exc:
            self.get_logger().fatal(f"{self.path}: writing failed ({exc!r}); it holds what came before")
            return False
        counts = {name: self.writer.bag.message_counts[c] for name, c in self.channels.items()}
        after = f"; {self.after_stop} came after the stop signal, not recorded" if self.after_stop else ""
        self.get_logger().info(f"wrote {self.path}: {counts}" + (f"; DROPPED {dropped}" if dropped else "") + after)
        return True


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def main(args=None):
    # No rclpy signal handlers (they would shut the context down at once). Python runs a
    # handler only when the main thread gets back to Python, up to a spin timeout later, so
    # the C-level handler's wake-up byte is what counts: a thread blocked on that pipe takes
    # the stop time the moment the signal arrives, whichever thread the kernel chose.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    wake_read, wake_write = os.pipe()
    os.set_blocking(wake_write, False)
    signal.set_wakeup_fd(wake_write, warn_on_full_buffer=False)
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda *_: None)  # the wake-up byte does the work
    try:
        recorder = Recorder()
    except (ValueError, OSError, ros2msg.DefinitionError, ParameterException) as exc:
        print(f"recorder: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    # rclpy's C++ events executor takes a message for about 40 % of the CPU time of the
    # SingleThreadedExecutor (bench_recorder: 0.3 vs 0.7 cores at 5 kHz). It does not
    # pass MessageInfo to callbacks, hence time.time_ns() as the receive time.
    executor = EventsExecutor()
    executor.add_node(recorder)

    def wait_for_signal():
        while True:
            sig = os.read(wake_read, 1)
            if not sig or sig[0] in STOP_SIGNALS:
                break
        recorder.stop_ns = time.time_ns()  # first: every later callback sees it
        if sig:
            recorder.get_logger().info(f"{signal.Signals(sig[0]).name}: stopping")
        stop.set()
        executor.wake()

    threading.Thread(target=wait_for_signal, name="stop-signal", daemon=True).start()
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        recorder.take_backlog()
    except ExternalShutdownException:
        pass
    finally:
        ok = recorder.finish()
        executor.shutdown()
        recorder.destroy_node()
        rclpy.try_shutdown()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
