"""Reading recorded bags for the replay analysis: per-topic time series, designs, episode events.

Pure: numpy, rosbags, mcap, tentacle_model and the topic contract (``tentacle_interfaces.contract``:
the topic types it checks, the episode events and outcomes; a design topic's messages are checked
with ``tentacle_ros.convert.design_from_msg``, which imports the ROS message classes); no rclpy.
The bags are read with an independent reader, ``rosbags.highlevel.AnyReader``, whose message
types are rebuilt from the schemas in the bag itself, so the analysis checks what was written, not what our own
code believes it wrote. A bag is a rosbag2 directory (``NAME/metadata.yaml`` +
``NAME/NAME_0.mcap``, what the recorder writes) or a single MCAP file (older recordings in
``bags/``). A killed recorder's bag (no MCAP summary, no metadata.yaml) is mended into a
copy first with :func:`tentacle_policy.bag_dir.recover_bag` (a single file:
:func:`tentacle_policy.mcap_writer.recover`); the input is never modified.

What a bag must hold (topic names match by their last path component, so any namespace
works): ``episode`` (tentacle_interfaces/msg/Episode, START and END of each episode),
``joint_states`` and usually ``winch_commands``, ``winch_states``, ``end_effector``
(contract types), the design (the recorder's ``design`` metadata record with key
``yaml``, else the ``design`` topic; ``design=`` overrides both), and optionally
``true_joint_states`` (emulated rig: the chain's true joint angles).

Times are header stamps (ns since the epoch; the log time where a stamp is zero),
converted to float seconds relative to the bag's first log time so that 5 ms grids and
interpolation keep sub-microsecond precision.

* :func:`read_bag`: one bag -> :class:`BagData` (a :class:`Series` per topic, the
  episode events, the designs with their receive times, notes);
* :func:`design_at`: the design in force at a time.

The analysis itself (episodes, Tables I and II) is :mod:`tentacle_policy.analysis`.
"""
from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import yaml

from tentacle_interfaces.contract import TOPICS
from tentacle_model import DesignError, TendonDesign
from tentacle_model.names import joint_names, winch_names
from tentacle_policy.bag_dir import recover_bag
from tentacle_policy.mcap_writer import MAGIC as MCAP_MAGIC
from tentacle_policy.mcap_writer import recover

MODES = ("open", "closed")  # an episode's mode: its events' closed_loop False, True
# topic (last name component) -> its contract type: the topics the analysis reads
TYPES = {name: TOPICS[name].type for name in ("winch_commands", "winch_states", "joint_states",
                                              "true_joint_states", "end_effector", "episode", "design")}
REQUIRED = ("episode", "joint_states")


class AnalysisError(ValueError):
    """Input the analysis cannot use; the message names the file and the rule it breaks."""


@dataclasses.dataclass
class Series:
    """Samples of one topic sorted by stamp: ``t`` (K,) s since the bag's origin, ``values`` (K, D)."""

    t: np.ndarray
    values: np.ndarray

    @classmethod
    def empty(cls, width: int) -> "Series":
        return cls(np.zeros(0), np.zeros((0, width)))

    def __len__(self) -> int:
        return len(self.t)

    def interpolate(self, t: np.ndarray) -> np.ndarray:
        """(len(t), D) linear in time; NaN outside [first, last] stamp (never extrapolated)."""
        out = np.full((len(t), self.values.shape[1]), np.nan)
        if len(self) == 0:
            return out
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        for d in range(self.values.shape[1]):
            out[inside, d] = np.interp(t[inside], self.t, self.values[:, d])
        return out

    def last_in(self, start: float, stop: float, include_stop: bool = False) -> int:
        """Index of the last sample with start <= t < stop (<= stop if include_stop), or -1."""
        i = int(np.searchsorted(self.t, stop, side="right" if include_stop else "left")) - 1
        return i if i >= 0 and self.t[i] >= start else -1


@dataclasses.dataclass
class EpisodeEvent:
    t: float  # s since the bag's origin
    id: int
    event: int
    goal: tuple[float, float]
    closed_loop: bool
    policy_id: str
    outcome: int
    final_distance: float  # m, as published (NaN: unknown)
    reason: str = ""  # why it ended (bags recorded before the field existed: "")
    steps: int = -1  # control steps sent (-1: not recorded)
    horizon: int = -1  # control steps it was to run (-1: not recorded)


@dataclasses.dataclass
class BagData:
    """One bag's contents, decoded: the inputs of the analysis."""

    path: Path  # as given
    read_path: Path  # what was read (the mended copy for a killed recorder's file)
    origin_ns: int  # the bag's first log time; every ``t`` is (stamp - origin_ns) / 1e9
    topics: dict[str, str]  # name -> full topic used
    joints: Series  # (K, N) rad
    winches: Series  # (K, M) rad
    commands: Series  # (K, M) rad
    tip: Series  # (K, 2) m
    truth: Series | None  # (K, N) rad
    events: list[EpisodeEvent]
    designs: list[tuple[float, TendonDesign, str]]  # (t, design, where it came from)
    notes: list[str]


# --- reading a bag ---------------------------------------------------------------------------
def _stamp_ns(header_stamp, log_time: int) -> int:
    ns = int(header_stamp.sec) * 1_000_000_000 + int(header_stamp.nanosec)
    return ns if ns != 0 else int(log_time)


def _design_from_yaml_text(text: str) -> TendonDesign:
    """What ``TendonDesign.from_yaml`` reads, from the text of a design file."""
    data = yaml.safe_load(text)
    if isinstance(data, dict):
        data = {k: v for k, v in data.items() if k != "meta"}
    return TendonDesign.from_dict(data)


def _check_file(path: Path) -> None:
    if not path.exists():
        raise AnalysisError(f"{path}: no such file or directory")
    if path.is_file():
        with open(path, "rb") as fh:
            if fh.read(8) != MCAP_MAGIC:
                raise AnalysisError(f"{path}: not an MCAP file (an MCAP bag starts with the magic bytes "
                                    "\\x89MCAP0\\r\\n)")
    elif not path.is_dir():
        raise AnalysisError(f"{path}: not a file or a rosbag2 directory")


def _metadata(read_path: Path, notes: list[str]) -> list[tuple[str, dict]]:
    """The MCAP metadata records (name, dict) of the bag's files (mcap's reader)."""
    from mcap.reader import make_reader

    records = []
    for file in [read_path] if read_path.is_file() else sorted(read_path.glob("*.mcap")):
        try:
            with open(file, "rb") as fh:
                records += [(r.name, dict(r.metadata)) for r in make_reader(fh).iter_metadata()]
        except Exception as exc:  # metadata is optional: the topics still carry everything
            notes.append(f"{file}: metadata records unreadable ({exc}); designs only from the design topic")
    return records


def _pick_topics(path: Path, connections) -> dict[str, object]:
    """name -> the connection to use, matching topics by their last path component."""
    by_name: dict[str, list] = {}
    for c in connections:
        name = c.topic.rstrip("/").rsplit("/", 1)[-1]
        if name in TYPES:
            by_name.setdefault(name, []).append(c)
    missing = [n for n in REQUIRED if n not in by_name]
    if missing:
        raise AnalysisError(f"{path}: no {' or '.join(missing)} topic (the analysis needs "
                            f"{', '.join(REQUIRED)}; found {sorted({c.topic for c in connections})})")
    # Several namespaces: take each topic from the namespace of the episode topic.
    home = by_name["episode"][0].topic.rsplit("/", 1)[0]
    chosen = {}
    for name, conns in by_name.items():
        topics = sorted({c.topic for c in conns})
        if len(topics) > 1:
            topics = [t for t in topics if t.rsplit("/", 1)[0] == home] or topics
            if len(topics) != 1:
                raise AnalysisError(f"{path}: several {name} topics ({', '.join(topics)}) and none in the "
                                    f"episode topic's namespace {home!r}: cannot tell which to use")
        chosen[name] = [c for c in conns if c.topic == topics[0]]
        for c in chosen[name]:
            if c.msgtype != TYPES[name]:
                raise AnalysisError(f"{path}: topic {c.topic} has type {c.msgtype}; the topic contract says "
                                    f"{TYPES[name]}")
    return chosen


def _read_messages(path: Path, read_path: Path):
    """(connections by name, {name: [(log_time, msg)]}, first log time) via rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader

    with AnyReader([read_path]) as reader:
        chosen = _pick_topics(path, reader.connections)
        name_of = {id(c): n for n, cs in chosen.items() for c in cs}
        wanted = [c for cs in chosen.values() for c in cs]
        out: dict[str, list] = {n: [] for n in chosen}
        first = None
        for c, log_time, raw in reader.messages(connections=wanted):
            first = log_time if first is None else min(first, log_time)
            try:
                msg = reader.deserialize(raw, c.msgtype)
            except Exception as exc:
                raise AnalysisError(f"{path}: a {c.topic} message at log time {log_time} does not decode as "
                                    f"{c.msgtype} ({exc})") from None
            out[name_of[id(c)]].append((log_time, msg))
        start = getattr(reader, "start_time", None)
        first = first if first is not None else (start or 0)
    return {n: cs[0].topic for n, cs in chosen.items()}, out, int(first)


def _read_or_mend(path: Path, out_dir: Path, notes: list[str]):
    """(read path, topics, messages, origin): the bag, or its mended copy in ``out_dir/recovered``."""
    try:
        return (path, *_read_messages(path, path))
    except AnalysisError:
        raise
    except Exception as first_error:  # the reader needs the summary (and metadata.yaml): mend, retry
        read_path = out_dir / "recovered" / path.name
        read_path.parent.mkdir(parents=True, exist_ok=True)
        if read_path.is_dir():  # our own output of an earlier run
            shutil.rmtree(read_path)
        else:
            read_path.unlink(missing_ok=True)
        mend = recover_bag if path.is_dir() else recover
        try:
            kept = mend(path, read_path)
            read = _read_messages(path, read_path)
        except AnalysisError:
            raise
        except Exception as exc:
            raise AnalysisError(f"{path}: unreadable bag ({first_error}) and mending it failed ({exc})") from None
        notes.append(f"{path}: unfinished bag (no MCAP summary or metadata.yaml: the recorder was killed?; the "
                     f"reader said \"{first_error}\"); mended into {read_path} with {mend.__module__}."
                     f"{mend.__name__}, {kept} messages kept")
        return (read_path, *read)


def _read_designs(path, read_path, topics, messages, origin, notes) -> list[tuple[float, TendonDesign, str]]:
    """(t s since the origin, design, source), sorted by t: the metadata records, else the topic."""
    designs = []
    for name, record in _metadata(read_path, notes):
        if name == "design" and "yaml" in record:
            try:
                d = _design_from_yaml_text(record["yaml"])
            except (DesignError, yaml.YAMLError) as exc:
                notes.append(f"{path}: design metadata record ignored ({exc})")
                continue
            t_ns = int(record.get("received_time_ns") or origin)
            designs.append(((t_ns - origin) / 1e9, d, f"metadata record 'design' ({record.get('name', '')!r})"))
    if not designs and messages.get("design"):
        # ros_convert imports the ROS message classes (not rclpy); it only reads the fields
        from tentacle_ros.convert import design_from_msg

        for log_time, msg in messages["design"]:
            try:
                designs.append(((log_time - origin) / 1e9, design_from_msg(msg),
                                f"topic {topics['design']} ({msg.name!r})"))
            except DesignError as exc:
                notes.append(f"{path}: design message ignored ({exc})")
    designs.sort(key=lambda item: item[0])
    return designs


def _positions(path, topic, samples, names, origin, notes, kind, partial=False, repeats=False) -> Series:
    """A JointState topic as a Series, positions mapped by name (or in order when unnamed).

    ``partial``: a message may name some of ``names`` only (the driver publishes the servos
    that answered in a cycle); the others keep their last value, and rows start once each
    has one. ``repeats``: a message with the stamp and positions of the one before is the
    same sample sent again (the policy's command keep-alive) and is one row, not two.
    """
    t, rows, bad = [], [], 0
    last = np.full(len(names), np.nan)
    for log_time, msg in samples:
        pos = np.asarray(msg.position, dtype=np.float64)
        got = list(msg.name)
        if not np.all(np.isfinite(pos)):  # the message's own values; a merged gap is not its fault
            bad += 1
            continue
        if got:
            known = set(got) <= set(names) if partial else sorted(got) == sorted(names)
            if not known or len(got) != len(pos) or len(set(got)) != len(got):
                bad += 1
                continue
            index = {n: i for i, n in enumerate(got)}
            pos = np.array([pos[index[n]] if n in index else last[k] for k, n in enumerate(names)])
        elif len(pos) != len(names):
            bad += 1
            continue
        last = pos
        if not np.all(np.isfinite(pos)):
            continue  # partial, and some winch has not been heard from yet
        stamp = _stamp_ns(msg.header.stamp, log_time)
        if repeats and t and stamp == t[-1] and np.array_equal(pos, rows[-1]):
            continue
        if partial and t and stamp == t[-1]:
            rows[-1] = pos  # the rest of the same sample: it completes the row, not a second one
            continue
        t.append(stamp)
        rows.append(pos)
    if bad:
        notes.append(f"{path}: {bad} {topic} message(s) skipped: not exactly the {kind} names "
                     f"{names[0]}..{names[-1]} of the design, or not finite")
    return _series(t, rows, len(names), origin)


def _series(t_ns, rows, width, origin) -> Series:
    if not t_ns:
        return Series.empty(width)
    t = (np.asarray(t_ns, dtype=np.int64) - origin) / 1e9
    order = np.argsort(t, kind="stable")
    return Series(t[order], np.asarray(rows, dtype=np.float64).reshape(len(t_ns), width)[order])


def read_bag(path: str | Path, out_dir: str | Path, design: TendonDesign | None = None) -> BagData:
    """Decode one bag (a rosbag2 directory or an MCAP file); mend a killed recorder's bag first.

    A bag that the reader rejects (a killed recorder leaves no summary, no metadata.yaml)
    is copied, every complete record kept, into ``out_dir/recovered/<its name>`` with
    :func:`tentacle_policy.bag_dir.recover_bag` (a file: :func:`tentacle_policy.mcap_writer.recover`);
    the input is never modified.

    Raises:
        AnalysisError: naming the file and the rule (missing, not an MCAP, unrecoverable,
            no episode or joint_states topic, a topic of the wrong type, no design).
    """
    path = Path(path)
    _check_file(path)
    notes: list[str] = []
    read_path, topics, messages, origin = _read_or_mend(path, Path(out_dir), notes)
    # Designs: the recorder's metadata records (the YAML it wrote), else the design topic.
    designs = _read_designs(path, read_path, topics, messages, origin, notes)
    if design is not None:  # after the bag's designs: their notes are still given
        recorded = sorted({d.digest() for _, d, _ in designs} - {design.digest()})
        if recorded:  # an error of the wrong design is no sim-vs-real error: say it loudly
            notes.append(f"{path}: WARNING: --design has digest {design.digest()[:12]}, the bag recorded "
                         f"{', '.join(r[:12] for r in recorded)}; every error below is against --design, "
                         "not the design the rig ran")
        designs = [(-math.inf, design, "--design (overrides the bag)")]
    if not designs:
        raise AnalysisError(f"{path}: no design (neither a 'design' metadata record with 'yaml' nor a valid "
                            "design topic message); pass the design file with --design")
    first = designs[0][1]
    if any(d.num_joints != first.num_joints or d.num_winches != first.num_winches for _, d, _ in designs):
        notes.append(f"{path}: designs of different sizes in one bag; states are read with the first one's "
                     f"N={first.num_joints}, M={first.num_winches}")
    joints, winches = joint_names(first.num_joints), winch_names(first.num_winches)

    def states(name, names, kind):
        if name not in messages:
            return Series.empty(len(names))
        return _positions(path, topics[name], messages[name], names, origin, notes, kind,
                          partial=name == "winch_states", repeats=name == "winch_commands")

    tip = [(_stamp_ns(msg.header.stamp, log_time), (msg.point.x, msg.point.y))
           for log_time, msg in messages.get("end_effector", [])]
    events = [EpisodeEvent((_stamp_ns(msg.stamp, log_time) - origin) / 1e9, int(msg.id), int(msg.event),
                           (msg.goal.x, msg.goal.y), bool(msg.closed_loop), str(msg.policy_id), int(msg.outcome),
                           float(msg.final_distance), str(getattr(msg, "reason", "")), int(getattr(msg, "steps", -1)),
                           int(getattr(msg, "horizon", -1))) for log_time, msg in messages["episode"]]
    events.sort(key=lambda e: e.t)
    truth = states("true_joint_states", joints, "joint")
    bag = BagData(
        path=path, read_path=read_path, origin_ns=origin, topics=topics,
        joints=states("joint_states", joints, "joint"),
        winches=states("winch_states", winches, "winch"),
        commands=states("winch_commands", winches, "winch"),
        tip=_series([t for t, _ in tip], [xy for _, xy in tip], 2, origin),
        # only the emulated rig publishes the truth (the recorder may keep an empty channel)
        truth=truth if len(truth) else None,
        events=events, designs=designs, notes=notes)
    for name, series, needed_by in (("joint_states", bag.joints, "Table II"),
                                    ("winch_commands", bag.commands, "Table II (b) and the lag"),
                                    ("winch_states", bag.winches, "Table II (a)"),
                                    ("end_effector", bag.tip, "Table I and the end effector errors")):
        if len(series) == 0:
            notes.append(f"{path}: no {name} messages; {needed_by} left out for this bag")
    return bag


def design_at(bag: BagData, t: float) -> TendonDesign:
    """The design in force at ``t`` s (the latest received before it; the first one before any)."""
    chosen = bag.designs[0][1]
    for t_design, d, _ in bag.designs:
        if t_design <= t:
            chosen = d
    return chosen
