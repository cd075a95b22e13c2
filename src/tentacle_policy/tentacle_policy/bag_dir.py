"""rosbag2 bag directories, laid out as Jazzy's ``ros2 bag record -s mcap -o DIR/NAME`` writes them.

A bag is a directory ``NAME/`` holding ``NAME_0.mcap`` and ``metadata.yaml``
(``rosbag2_bagfile_information``, version 9: storage ``mcap``, duration, starting time,
message counts, each topic's name, type, serialization format, offered QoS profiles and
RIHS01 type hash, the file list, ``custom_data``, ``ros_distro``). Inside the MCAP, as
rosbag2_storage_mcap writes it, a ``rosbag2`` metadata record holds ``serialized_metadata``
(the same metadata as YAML, without the outer key): once when the file is opened (so a
killed recorder's file still names its ROS distro and custom data) and again, complete,
before the summary.

* :class:`BagDirWriter`: a :class:`~tentacle_policy.mcap_writer.BagWriter` that creates
  the directory and writes metadata.yaml once its MCAP file is finished.
* :func:`reindex`: metadata.yaml from the finished MCAP files of a directory (what
  ``ros2 bag reindex`` does).
* :func:`recover_bag`: a killed recorder's directory (MCAP without summary, no
  metadata.yaml) mended into a new, complete bag directory.

Times are ns since the epoch (the messages' log times). No ROS imports.
"""
from __future__ import annotations

import dataclasses
import os
import re
import shutil
from pathlib import Path

import yaml
from mcap.reader import make_reader

from tentacle_policy.mcap_writer import BagWriter, recover

VERSION = 9  # rosbag2_bagfile_information version of Jazzy
STORAGE = "mcap"
METADATA_FILE = "metadata.yaml"
RECORD = "rosbag2"  # the MCAP metadata record rosbag2_storage_mcap writes
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


def ros_distro() -> str:
    """The ROS distro a recording names: $ROS_DISTRO, else ``jazzy`` (unset with the wheels)."""
    return os.environ.get("ROS_DISTRO") or "jazzy"


def check_bag_name(name: str) -> str:
    """``name`` if it is a plain bag directory name (letters, digits, ``_.+-``; no path)."""
    if not _NAME.match(name) or name in (".", ".."):
        raise ValueError(f"bag name {name!r}: must be a plain directory name (letters, digits, '_', '.', '+', "
                         "'-', starting with a letter or digit), not a path")
    return name


@dataclasses.dataclass
class TopicStats:
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: str  # the channel's YAML text
    type_hash: str  # RIHS01_...
    message_count: int


@dataclasses.dataclass
class FileStats:
    path: str  # relative to the bag directory
    start: int  # ns, first log time (0 without messages)
    end: int  # ns, last log time
    message_count: int


def bag_metadata(files: list[FileStats], topics: list[TopicStats], custom_data: dict[str, str] | None = None,
                 distro: str | None = None) -> dict:
    """``rosbag2_bagfile_information`` (version 9) of a bag of ``files`` holding ``topics``."""
    used = [f for f in files if f.message_count]
    start = min((f.start for f in used), default=0)
    end = max((f.end for f in used), default=0)

    def span(a, b):
        return {"starting_time": {"nanoseconds_since_epoch": a}, "duration": {"nanoseconds": b - a}}

    return {
        "version": VERSION,
        "storage_identifier": STORAGE,
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                                # version 9: a list of profiles (the MCAP channel keeps it as text)
                                "offered_qos_profiles": yaml.safe_load(t.offered_qos_profiles) or [],
                                "type_description_hash": t.type_hash},
             "message_count": t.message_count} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [{"path": f.path, **span(f.start, f.end), "message_count": f.message_count} for f in files],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": distro or ros_distro(),
    }


def _dump(info: dict) -> str:
    return yaml.safe_dump(info, sort_keys=False, default_flow_style=False)


def write_metadata(directory: Path, info: dict) -> Path:
    """Write ``directory/metadata.yaml`` (atomically: a reader never sees half a file)."""
    path = Path(directory) / METADATA_FILE
    tmp = path.with_suffix(".yaml.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(_dump({"rosbag2_bagfile_information": info}))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


class BagDirWriter(BagWriter):
    """A new bag directory ``directory`` (created; it must not exist) with one MCAP file.

    Writes like :class:`BagWriter` into ``<directory>/<name>_0.mcap``; :meth:`close`
    writes the complete ``rosbag2`` record, finishes the file, then writes metadata.yaml.

    Parameters
    ----------
    directory : the bag directory (its parents are created); its name must pass
        :func:`check_bag_name`.
    custom_data : str -> str, the bag's ``custom_data`` (``ros2 bag record --custom-data``).
    **kwargs : passed to :class:`BagWriter` (chunk_size, flush_period, find_msg_file).
    """

    def __init__(self, directory: str | Path, *, custom_data: dict[str, str] | None = None, **kwargs):
        directory = Path(directory)
        check_bag_name(directory.name)
        directory.parent.mkdir(parents=True, exist_ok=True)
        directory.mkdir()  # FileExistsError: a recording is never overwritten
        self.directory = directory
        self.custom_data = dict(custom_data or {})
        try:
            super().__init__(directory / f"{directory.name}_0.mcap", **kwargs)
            self.add_metadata(RECORD, {"serialized_metadata": _dump(self.metadata())})
        except BaseException:
            shutil.rmtree(directory, ignore_errors=True)  # ours, just created: nothing recorded yet
            raise

    def metadata(self) -> dict:
        """The bag's metadata.yaml content so far (``rosbag2_bagfile_information``)."""
        count = sum(self.message_counts.values())
        file = FileStats(self.path.name, self.first_log_time or 0, self.last_log_time or 0, count)
        topics = [TopicStats(topic, type_name, "cdr", qos, hash_, self.message_counts[channel])
                  for channel, (topic, type_name, qos, hash_) in self.topics.items()]
        return bag_metadata([file], topics, self.custom_data)

    def close(self) -> None:
        """Finish the MCAP file (the complete ``rosbag2`` record, the summary), then metadata.yaml."""
        if self.closed:
            return
        info = self.metadata()
        try:
            self.add_metadata(RECORD, {"serialized_metadata": _dump(info)})
        finally:
            super().close()
        write_metadata(self.directory, info)


def mcap_files(directory: Path) -> list[Path]:
    """The .mcap files of a bag directory, in split order (``NAME_0``, ``NAME_1``, ...)."""
    def order(path: Path):
        match = re.search(r"_(\d+)\.mcap$", path.name)
        return (int(match.group(1)) if match else -1, path.name)

    return sorted(Path(directory).glob("*.mcap"), key=order)


def _file_stats(path: Path, relative: str) -> tuple[FileStats, list[TopicStats], dict]:
    """A finished MCAP file's statistics, topics and last ``rosbag2`` record (its YAML, parsed)."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        try:
            summary = reader.get_summary()
        except Exception as exc:  # mcap raises several kinds for a file without footer
            raise ValueError(f"{path}: no MCAP summary ({exc}); an unfinished file: recover the bag") from None
        if summary is None or summary.statistics is None:
            raise ValueError(f"{path}: no MCAP summary statistics; an unfinished file: recover the bag")
        records = [r.metadata for r in reader.iter_metadata() if r.name == RECORD]
    stats = summary.statistics
    topics = []
    for channel_id, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        topics.append(TopicStats(channel.topic, schema.name if schema else "", channel.message_encoding,
                                 channel.metadata.get("offered_qos_profiles", ""),
                                 channel.metadata.get("topic_type_hash", ""),
                                 stats.channel_message_counts.get(channel_id, 0)))
    count = stats.message_count
    file = FileStats(relative, stats.message_start_time if count else 0, stats.message_end_time if count else 0,
                     count)
    last = {}
    if records and "serialized_metadata" in records[-1]:
        last = yaml.safe_load(records[-1]["serialized_metadata"]) or {}
    return file, topics, last if isinstance(last, dict) else {}


def reindex(directory: str | Path) -> dict:
    """Write ``directory/metadata.yaml`` from its finished MCAP files, as ``ros2 bag reindex`` does.

    Counts, times, topics, QoS and type hashes come from each file's summary; ``custom_data``
    and ``ros_distro`` from the last file's ``rosbag2`` record. Returns the metadata written.
    Raises ValueError for a directory without .mcap files or with an unfinished one.
    """
    directory = Path(directory)
    paths = mcap_files(directory)
    if not paths:
        raise ValueError(f"{directory}: no .mcap file (not a bag directory of the mcap storage)")
    files, topics, record = [], {}, {}
    for path in paths:
        file, file_topics, record = _file_stats(path, path.name)
        files.append(file)
        for t in file_topics:  # a topic split over several files: one entry, counts summed
            if t.name in topics:
                topics[t.name].message_count += t.message_count
            else:
                topics[t.name] = t
    info = bag_metadata(files, list(topics.values()), record.get("custom_data"), record.get("ros_distro"))
    write_metadata(directory, info)
    return info


def recover_bag(src: str | Path, dst: str | Path) -> int:
    """Mend the bag directory ``src`` of a killed recorder into the new bag directory ``dst``.

    Every complete record of each MCAP file is copied (:func:`tentacle_policy.mcap_writer.recover`)
    into ``dst/<dst name>_<i>.mcap``, then metadata.yaml is written (:func:`reindex`). ``src``
    is never modified; ``dst`` must not exist (FileExistsError) and is removed again when
    mending fails. Returns the number of messages kept.
    """
    src, dst = Path(src), Path(dst)
    check_bag_name(dst.name)
    paths = mcap_files(src)
    if not paths:
        raise ValueError(f"{src}: no .mcap file (not a bag directory of the mcap storage)")
    dst.mkdir()
    try:
        kept = sum(recover(path, dst / f"{dst.name}_{i}.mcap") for i, path in enumerate(paths))
        reindex(dst)
    except BaseException:
        shutil.rmtree(dst, ignore_errors=True)
        raise
    return kept
