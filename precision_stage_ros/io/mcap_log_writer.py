"""Writing an MCAP log in the rosbag2 layout (ROS-free): ``McapLogWriter`` takes serialized
messages (bytes, as rclpy hands them out with ``raw=True``), the topics' types and QoS, the
nodes' parameter snapshots and how the run ended (``RunRecord``); :mod:`.mcap_log` reads it
back."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from ..errors import LogError
from .mcap_log import RUN_RECORD, QosDescription, RunRecord
from .mcap_writer import ChunkedMcapWriter
from .msgdef import concatenated_definition

# The logger's compression parameter → the chunk records' compression field.
_COMPRESSION = {"zstd": "zstd", "lz4": "lz4", "none": ""}


class McapLogWriter:
    """A ros2-profile MCAP file of raw CDR messages."""

    def __init__(
        self,
        path: str | Path,
        *,
        compression: str = "zstd",
        chunk_size_bytes: int = 1 << 20,
        library: str = "precision_stage_ros",
        overwrite: bool = True,
    ):
        self.path = Path(path)
        if compression not in _COMPRESSION:
            raise LogError(
                f"compression: value {compression!r} is not one of {', '.join(_COMPRESSION)}"
            )
        try:
            self._file: IO[bytes] = self.path.open("wb" if overwrite else "xb")
        except FileExistsError:
            raise LogError(
                f"log {str(self.path)!r} already exists; choose another "
                "output_path, or set overwrite to replace it"
            ) from None
        except OSError as exc:
            raise LogError(f"cannot write log {str(self.path)!r}: {exc.strerror}") from None
        self._writer = ChunkedMcapWriter(
            self._file, chunk_size=chunk_size_bytes, compression=_COMPRESSION[compression]
        )
        self._guard(self._writer.start, "ros2", library)
        self._schemas: dict[str, int] = {}
        self.message_counts: dict[str, int] = {}
        self._topic_of: dict[int, str] = {}
        self._types: dict[str, str] = {}
        self._qos: dict[str, str] = {}
        self.closed = False

    def _guard(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except OSError as exc:
            raise self._write_failed(exc) from None

    def _write_failed(self, exc: OSError) -> LogError:
        # A full disk or a vanished directory: say so at once, never lose silently.
        return LogError(f"writing log {str(self.path)!r} failed: {exc.strerror or exc}")

    def add_topic(self, topic: str, type_name: str, *, qos: QosDescription | None = None) -> int:
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            schema_id = self._guard(
                self._writer.register_schema,
                type_name,
                "ros2msg",
                concatenated_definition(type_name).encode(),
            )
            self._schemas[type_name] = schema_id
        metadata = {"offered_qos_profiles": (qos or QosDescription()).offered_qos_profiles_yaml()}
        channel_id: int = self._guard(
            self._writer.register_channel, topic, "cdr", schema_id, metadata
        )
        self._topic_of[channel_id] = topic
        self._types[topic] = type_name
        self._qos[topic] = metadata["offered_qos_profiles"]
        self.message_counts[topic] = 0
        return channel_id

    def write(
        self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None
    ) -> None:
        topic = self._topic_of[channel_id]
        seq = self.message_counts[topic]  # the channel's sequence number
        try:  # inline, not _guard: this is the logger's per-message path
            self._writer.add_message(
                channel_id,
                log_time_ns,
                data,
                log_time_ns if publish_time_ns is None else publish_time_ns,
                seq,
            )
        except OSError as exc:
            raise self._write_failed(exc) from None
        self.message_counts[topic] = seq + 1

    def write_rows(
        self,
        channel_ids: Sequence[int],
        log_times_ns: npt.ArrayLike,
        payloads: Sequence[npt.NDArray[np.uint8]],
    ) -> None:
        """Row k: one message on each channel in turn, at log_times_ns[k], its bytes
        row k of the channel's payload array: the file :meth:`write` makes of the same
        messages in that order, byte for byte (ChunkedMcapWriter.add_rows)."""
        topics = [self._topic_of[c] for c in channel_ids]
        self._guard(
            self._writer.add_rows,
            channel_ids,
            log_times_ns,
            payloads,
            [self.message_counts[t] for t in topics],
        )
        rows = len(np.asarray(log_times_ns).reshape(-1))
        for topic in topics:
            self.message_counts[topic] += rows

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._guard(self._writer.add_metadata, name, dict(values))

    def add_parameters(self, node: str, values: Mapping[str, object]) -> None:
        """One node's parameters as a metadata record (values JSON-encoded)."""
        self.add_metadata(node, {name: json.dumps(value) for name, value in values.items()})

    def rosbag2_metadata_yaml(self) -> str:
        """rosbag2's BagMetadata, as its MCAP storage plugin stores it."""
        start, end = self._writer.message_time_range() or (0, 0)
        duration = end - start
        total = sum(self.message_counts.values())
        lines = [
            "version: 9",
            "storage_identifier: mcap",
            "duration:",
            f"  nanoseconds: {duration}",
            "starting_time:",
            f"  nanoseconds_since_epoch: {start}",
            f"message_count: {total}",
            "topics_with_message_count:",
        ]
        for topic, count in self.message_counts.items():
            qos = json.dumps(self._qos[topic])  # a YAML double-quoted scalar
            lines += [
                "  - topic_metadata:",
                f"      name: {topic}",
                f"      type: {self._types[topic]}",
                "      serialization_format: cdr",
                f"      offered_qos_profiles: {qos}",
                '      type_description_hash: ""',
                f"    message_count: {count}",
            ]
        lines += [
            'compression_format: ""',
            'compression_mode: ""',
            "relative_file_paths:",
            f"  - {self.path.name}",
            "files:",
            f"  - path: {self.path.name}",
            "    starting_time:",
            f"      nanoseconds_since_epoch: {start}",
            "    duration:",
            f"      nanoseconds: {duration}",
            f"    message_count: {total}",
            "custom_data: ~",
            "ros_distro: jazzy",
        ]
        return "\n".join(lines) + "\n"

    def close(self, run: RunRecord | None = None) -> None:
        """Finish the file: how the run ended, rosbag2 metadata, last chunk, summary
        and indices."""
        if self.closed:
            return
        self.closed = True
        try:
            if run is not None:
                self._guard(self._writer.add_metadata, RUN_RECORD, run.as_metadata())
            self._guard(
                self._writer.add_metadata,
                "rosbag2",
                {"serialized_metadata": self.rosbag2_metadata_yaml()},
            )
            self._guard(self._writer.finish)
            self._guard(self._file.flush)
            self._guard(os.fsync, self._file.fileno())
        finally:
            with contextlib.suppress(OSError):  # already reported by the guarded calls above
                self._file.close()
