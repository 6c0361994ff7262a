"""recorder: every ``/s3/*`` topic and ``/lowcmd``, ``/lowstate`` to MCAP in a rosbag2 folder.

Topics and their types are discovered from the graph every ``discovery_period`` s, so late
publishers are picked up. Each topic is subscribed raw (CDR bytes as received) with a QoS its
publishers accept: best effort if any publisher is best effort (``/lowcmd``, ``/lowstate``),
reliable otherwise; transient local when every publisher offers it (``/s3/selection``,
``/s3/bridge/state``), so their latched history is recorded too. Log time is the receive time,
publish time the sender's source timestamp. Hidden topics (a ``_`` name part, e.g. the action's
``/s3/execute/_action/*``) are left out, as rosbag2 does, unless ``include_hidden`` is set.

Parameters: ``output`` (the bag folder, new or empty; empty:
``$S3_ROOT/out/recordings/s3_<date>-<time>``), ``max_bag_size``
(bytes, 0 = no limit), ``max_bag_duration`` (s, 0 = no limit), ``flush_period`` (s: at most this
much is lost if the recorder is killed), ``discovery_period`` (s), ``compression`` (zstd, lz4,
none), ``queue_depth`` (subscription history per topic), ``include_hidden``.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from s3.errors import S3Error
from s3.record.bag_writer import BagWriter
from s3.record.msg_definition import (MessageDefinitionError, full_message_definition,
                                      share_dir_reader, split_type_name,
                                      type_hash_from_description)
from s3.record.rosbag2_metadata import OfferedQos
from s3.record.rotation import RotationPolicy
from s3_ros.node_runner import run_node

RECORDED_PREFIX = "/s3/"
ROBOT_TOPICS = ("/lowcmd", "/lowstate")

_HISTORY = {HistoryPolicy.SYSTEM_DEFAULT: "system_default", HistoryPolicy.KEEP_LAST: "keep_last",
            HistoryPolicy.KEEP_ALL: "keep_all"}
_RELIABILITY = {ReliabilityPolicy.SYSTEM_DEFAULT: "system_default",
                ReliabilityPolicy.RELIABLE: "reliable", ReliabilityPolicy.BEST_EFFORT: "best_effort"}
_DURABILITY = {DurabilityPolicy.SYSTEM_DEFAULT: "system_default",
               DurabilityPolicy.TRANSIENT_LOCAL: "transient_local",
               DurabilityPolicy.VOLATILE: "volatile"}
_LIVELINESS = {LivelinessPolicy.SYSTEM_DEFAULT: "system_default",
               LivelinessPolicy.AUTOMATIC: "automatic",
               LivelinessPolicy.MANUAL_BY_TOPIC: "manual_by_topic"}


def is_recorded(topic: str, include_hidden: bool = False) -> bool:
    """``/s3/*`` and the robot topics; hidden names (a part starting with ``_``) only on request."""
    if not (topic.startswith(RECORDED_PREFIX) or topic in ROBOT_TOPICS):
        return False
    return include_hidden or not any(part.startswith("_") for part in topic.split("/"))


def offered_qos(profile: QoSProfile) -> OfferedQos:
    """rclpy's QoS of a discovered publisher -> the form rosbag2 records."""
    return OfferedQos(
        history=_HISTORY.get(profile.history, "unknown"),
        depth=int(profile.depth),
        reliability=_RELIABILITY.get(profile.reliability, "unknown"),
        durability=_DURABILITY.get(profile.durability, "unknown"),
        deadline_ns=int(profile.deadline.nanoseconds),
        lifespan_ns=int(profile.lifespan.nanoseconds),
        liveliness=_LIVELINESS.get(profile.liveliness, "unknown"),
        liveliness_lease_duration_ns=int(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def subscription_qos(publishers: Iterable[QoSProfile], depth: int) -> QoSProfile:
    """A QoS every publisher in ``publishers`` matches (reliable and volatile when none is known)."""
    pubs = list(publishers)
    best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs)
    latched = bool(pubs) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def type_hash_text(type_hash) -> str:
    """rclpy's TypeHash -> ``RIHS01_<hex>`` ('' when unset)."""
    version = getattr(type_hash, "version", -1)
    value = bytes(getattr(type_hash, "value", b""))
    if version != 1 or not any(value):
        return ""
    return f"RIHS01_{value.hex()}"


def message_class(type_name: str):
    package, name = split_type_name(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise MessageDefinitionError(f"message type {type_name} is not installed: {exc}") from None


def default_output() -> Path:
    """``$S3_ROOT/out/recordings/s3_<date>-<time>`` (out/ is git-ignored), else under the cwd."""
    root = Path(os.environ["S3_ROOT"]) / "out" if os.environ.get("S3_ROOT") else Path(".")
    return root / "recordings" / datetime.now().strftime("s3_%Y_%m_%d-%H_%M_%S")


class _Recorded:
    """One subscribed topic: its subscription, QoS and count (to know if it may be re-created)."""

    def __init__(self, type_name: str, qos: QoSProfile) -> None:
        self.type_name = type_name
        self.qos = qos
        self.subscription = None
        self.received = 0


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        asked = str(self.declare_parameter("output", "").value)
        output = asked or str(default_output())
        max_size = int(self.declare_parameter("max_bag_size", 0).value)
        max_duration = float(self.declare_parameter("max_bag_duration", 0.0).value)
        flush_period = float(self.declare_parameter("flush_period", 1.0).value)
        discovery_period = float(self.declare_parameter("discovery_period", 1.0).value)
        compression = str(self.declare_parameter("compression", "zstd").value)
        self.queue_depth = int(self.declare_parameter("queue_depth", 1000).value)
        self.include_hidden = bool(self.declare_parameter("include_hidden", False).value)
        if flush_period <= 0 or discovery_period <= 0 or self.queue_depth < 1:
            raise S3Error(f"flush_period ({flush_period}) and discovery_period "
                          f"({discovery_period}) must be > 0 and queue_depth ({self.queue_depth}) >= 1")
        try:
            rotation = RotationPolicy(max_bytes=max_size, max_duration_s=max_duration)
        except ValueError as exc:
            raise S3Error(str(exc)) from None
        self.writer = BagWriter(Path(output), rotation=rotation, compression=compression)
        if str(self.writer.folder) != asked:  # the folder chosen, for whoever asks (the console)
            self.set_parameters([rclpy.parameter.Parameter(
                "output", rclpy.parameter.Parameter.Type.STRING, str(self.writer.folder))])
        self.read_msg = share_dir_reader(get_package_share_directory)
        self.recorded: dict[str, _Recorded] = {}
        self.refused: set[str] = set()
        self.write_errors = 0
        self._last_error_log = 0.0
        self.create_timer(flush_period, self.on_flush)
        self.create_timer(discovery_period, self.discover)
        self.discover()
        self.get_logger().info(
            f"recording /s3/* and {', '.join(ROBOT_TOPICS)} to {self.writer.folder} "
            f"(flush every {flush_period:g} s, rotate at {max_size or 'no'} bytes / "
            f"{max_duration or 'no'} s)")

    # -- discovery ------------------------------------------------------------------------
    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if not is_recorded(topic, self.include_hidden) or topic in self.refused or not types:
                continue
            try:
                self._subscribe(topic, types[0])
            except MessageDefinitionError as exc:
                self.refused.add(topic)
                self.get_logger().error(f"not recording {topic}: {exc}")

    def _subscribe(self, topic: str, type_name: str) -> None:
        publishers = [p for p in self.get_publishers_info_by_topic(topic)
                      if p.topic_type == type_name]
        qos = subscription_qos((p.qos_profile for p in publishers), self.queue_depth)
        entry = self.recorded.get(topic)
        if entry is not None:
            if not self._needs_new_subscription(entry, qos):
                return
            self.destroy_subscription(entry.subscription)
            self.get_logger().info(f"re-subscribing {topic}: publishers offer "
                                   f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}")
        else:
            self._register(topic, type_name, publishers)
            entry = self.recorded[topic] = _Recorded(type_name, qos)
        entry.qos = qos
        entry.subscription = self.create_subscription(
            message_class(type_name), topic,
            lambda data, info, topic=topic: self.on_message(topic, data, info), qos, raw=True)

    @staticmethod
    def _needs_new_subscription(entry: _Recorded, wanted: QoSProfile) -> bool:
        # A reliable reader does not match a best-effort writer: switch at once. Upgrading to
        # transient local only before anything arrived (its history would repeat messages).
        if wanted.reliability != entry.qos.reliability and \
                wanted.reliability == ReliabilityPolicy.BEST_EFFORT:
            return True
        return (entry.received == 0 and wanted.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and entry.qos.durability != DurabilityPolicy.TRANSIENT_LOCAL)

    def _register(self, topic: str, type_name: str, publishers: list) -> None:
        definition = full_message_definition(type_name, self.read_msg)
        type_hash = next((h for h in (type_hash_text(p.topic_type_hash) for p in publishers) if h),
                         "") or self._installed_type_hash(type_name)
        self.writer.add_topic(topic, type_name, definition,
                              [offered_qos(p.qos_profile) for p in publishers], type_hash)
        self.get_logger().info(f"recording {topic} [{type_name}] from {len(publishers)} publisher(s)")

    def _installed_type_hash(self, type_name: str) -> str:
        package, name = split_type_name(type_name)
        try:
            path = Path(get_package_share_directory(package)) / "msg" / f"{name}.json"
            return type_hash_from_description(path.read_text(), type_name)
        except (OSError, PackageNotFoundError, ValueError):
            return ""

    # -- messages -------------------------------------------------------------------------
    def on_message(self, topic: str, data: bytes, info) -> None:
        received = int(info.get("received_timestamp", 0)) or time.time_ns()
        sent = int(info.get("source_timestamp", 0)) or received
        entry = self.recorded[topic]
        entry.received += 1
        try:
            self.writer.write(topic, bytes(data), received, sent,
                              sequence=int(info.get("publication_sequence_number", 0)))
        except (S3Error, OSError) as exc:
            self._write_failed(exc)

    def on_flush(self) -> None:
        try:
            self.writer.flush()
        except (S3Error, OSError) as exc:
            self._write_failed(exc)

    def _write_failed(self, exc: Exception) -> None:
        self.write_errors += 1
        now = time.monotonic()
        if now - self._last_error_log >= 1.0:
            self._last_error_log = now
            self.get_logger().error(f"writing the bag failed ({self.write_errors} so far): {exc}")

    def stop(self) -> None:
        """Finish the current file (summary, footer) and the final metadata.yaml."""
        try:
            self.writer.close()
        except (S3Error, OSError) as exc:
            print(f"recorder: closing the bag failed: {exc}", flush=True)
            return
        print(f"recorder: wrote {self.writer.message_count} messages on {len(self.writer.topics)} "
              f"topics to {self.writer.folder} ({len(self.writer.files)} file(s))", flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, "recorder", args)


if __name__ == "__main__":
    raise SystemExit(main())
