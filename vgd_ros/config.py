"""Configuration shared by the nodes and the offline runner.

One YAML file in the standard ROS 2 form (``node_name: ros__parameters: {...}``) configures
everything: ``--ros-args --params-file config/vgd.yaml`` for the nodes, ``vgd run --config`` for
the offline runner. Each node's parameters are the fields of its settings dataclass, nested
dataclasses flattened with dots (``background.method``); their descriptions are the
``Attributes:`` sections of the dataclass docstrings, so code, parameters and documentation
cannot drift apart.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from vgd_ros.core.decomposition.vgd import DecompositionParams
from vgd_ros.core.fusion.occupancy import FusionParams, grid_from_bounds
from vgd_ros.core.ingest.silhouettes import IngestParams
from vgd_ros.core.model.params import LooseLimbedParams
from vgd_ros.core.types import GridGeometry
from vgd_ros.errors import ConfigError

__all__ = [
    "DEFAULT_CONFIG",
    "NODE_SETTINGS",
    "DecompositionSettings",
    "FusionSettings",
    "IngestSettings",
    "ModelSettings",
    "PipelineConfig",
    "build_settings",
    "check_params_files",
    "flatten_fields",
    "load_config",
]

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "config" / "vgd.yaml"

T = TypeVar("T")


#: Shortest ``idle_flush_s``: its timer ticks four times as often, in the image callbacks' thread.
MIN_IDLE_FLUSH_S = 0.05


@dataclass(frozen=True)
class IngestSettings:
    """Settings of the ``camera_ingest`` node.

    Attributes:
        frame_id: world frame expected in the rig calibration: a calibration whose
            header.frame_id is empty or another frame is rejected (logged once per frame); empty =
            accept the calibration's frame, whatever it is. The default is the frame that
            ``vgd synth`` and ``vgd import`` write.
        health_period_s: seconds between health checks: a warning while no valid rig calibration
            has arrived, and the check for silent cameras and cameras that drop frames.
        drop_warning_fraction: a camera that delivers this fraction fewer images than the
            busiest camera over a health period (or whose images the synchronizer cannot match
            at this rate) is reported as dropping frames. 0.2: since a camera that misses an
            instant is only left out of its set, a loss of a quarter of its images goes on
            without a word otherwise; a camera losing a tenth of its images stays far from it.
        idle_flush_s: seconds without any image (steady clock, also under sim time) after which
            the synchronizer emits the sets it would form if no image came any more, as ``vgd
            run`` does at the end of a bag (0: never; else at least 0.05). With jittered stamps
            the newest set waits for images that could still give it a smaller spread: without
            the flush the last capture instant before the cameras stop (a bag ends, a pause)
            never comes out. A stall of the images this long in mid-stream flushes too; an
            image arriving after it that would have made a better set is then dropped as late.
        ingest: cameras served, synchronization and background model.
    """

    frame_id: str = "world"
    health_period_s: float = 5.0
    drop_warning_fraction: float = 0.2
    idle_flush_s: float = 1.0
    ingest: IngestParams = field(default_factory=IngestParams)

    def __post_init__(self) -> None:
        if not self.health_period_s > 0:
            raise ValueError(f"health_period_s must be > 0, got {self.health_period_s!r}")
        if not (self.idle_flush_s == 0 or self.idle_flush_s >= MIN_IDLE_FLUSH_S):
            raise ValueError(
                f"idle_flush_s must be 0 (never) or >= {MIN_IDLE_FLUSH_S}, "
                f"got {self.idle_flush_s!r}"
            )
        if not 0 < self.drop_warning_fraction < 1:
            raise ValueError(
                f"drop_warning_fraction must be in (0, 1), got {self.drop_warning_fraction!r}"
            )


# The largest grid a params file may ask for: the fusion keeps a pixel table per camera (4 bytes
# a voxel each), so at 8 cameras this is already about 2.4 GB.
MAX_GRID_VOXELS = 1 << 26

# A ROS 2 topic name: tokens of letters, digits and underscores (not starting with a digit),
# joined by "/", optionally absolute ("/") or private ("~/"); "{...}" substitutions allowed.
_TOPIC_NAME = re.compile(r"(~/|/)?[A-Za-z_{][A-Za-z0-9_{}]*(/[A-Za-z_{][A-Za-z0-9_{}]*)*")


@dataclass(frozen=True)
class FusionSettings:
    """Settings of the ``occupancy_fusion`` node.

    Attributes:
        frame_id: world frame of the grid bounds, expected in the rig calibration: a calibration
            whose header.frame_id is empty or another frame is rejected (logged once per frame),
            since the grid would be laid out in the wrong frame; empty = accept the calibration's
            frame, whatever it is. As ``camera_ingest``'s ``frame_id``.
        inputs: silhouette topics to fuse; with several (one camera_ingest per camera host) their
            sets are synchronized by stamp first.
        grid_min: lower corner of the capture volume in the world frame, metres (x, y, z).
        grid_max: upper corner of the capture volume in the world frame, metres (x, y, z).
        resolution: voxel edge length, metres.
        max_interval_s: largest stamp spread between the input streams' sets, seconds.
        silent_timeout_s: an input whose stamps lag the newest stamp by more than this many
            seconds is left out of the sets until it speaks again (a camera host down); 0 =
            always wait for every input.
        health_period_s: seconds between health checks: a warning while no valid rig
            calibration has arrived, and the check for silent inputs.
        fusion: the Franco-Boyer fusion.
    """

    frame_id: str = "world"
    inputs: tuple[str, ...] = ("silhouettes",)
    grid_min: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    grid_max: tuple[float, float, float] = (1.0, 1.0, 2.0)
    resolution: float = 0.03125
    max_interval_s: float = 0.01
    silent_timeout_s: float = 1.0
    health_period_s: float = 5.0
    fusion: FusionParams = field(default_factory=FusionParams)

    def __post_init__(self) -> None:
        if not self.inputs:
            raise ValueError("inputs must name at least one silhouette topic, got none")
        for topic in self.inputs:
            if not isinstance(topic, str) or not _TOPIC_NAME.fullmatch(topic):
                raise ValueError(f"inputs: {topic!r} is not a valid ROS topic name")
        if len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f"inputs must be distinct topics, got {list(self.inputs)!r}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be a finite number > 0, got {self.resolution!r}")
        for name in ("grid_min", "grid_max"):
            corner = getattr(self, name)
            if len(corner) != 3 or not all(math.isfinite(v) for v in corner):
                raise ValueError(
                    f"{name} must be 3 finite numbers (x, y, z), got {list(corner)!r}"
                )
        if not all(lo < hi for lo, hi in zip(self.grid_min, self.grid_max)):
            raise ValueError(
                f"grid_max must exceed grid_min on every axis, got grid_min "
                f"{list(self.grid_min)!r} and grid_max {list(self.grid_max)!r}"
            )
        shape = self.geometry().shape
        if math.prod(shape) > MAX_GRID_VOXELS:
            raise ValueError(
                f"resolution {self.resolution!r} over the bounds gives a {shape[0]} x {shape[1]} "
                f"x {shape[2]} grid, more than {MAX_GRID_VOXELS} voxels (about 406³): raise "
                "resolution or shrink grid_min / grid_max"
            )
        if not self.health_period_s > 0:
            raise ValueError(f"health_period_s must be > 0, got {self.health_period_s!r}")
        if not self.silent_timeout_s >= 0:
            raise ValueError(f"silent_timeout_s must be >= 0, got {self.silent_timeout_s!r}")

    def geometry(self) -> GridGeometry:
        return grid_from_bounds(self.grid_min, self.grid_max, self.resolution)


@dataclass(frozen=True)
class DecompositionSettings:
    """Settings of the ``decomposition`` node.

    Attributes:
        decomposition: the Volume Geometric Decomposition.
    """

    decomposition: DecompositionParams = field(default_factory=DecompositionParams)


@dataclass(frozen=True)
class ModelSettings:
    """Settings of the ``loose_limbed_model`` node.

    Attributes:
        pair_timeout_s: an ellipsoid array waits this long (stamp time) for the labelled voxels
            of its frame (the model explains the voxels, so a frame needs both).
        part_voxels: publish ``part_voxels``, the model's part of every occupied voxel.
        model: the Loose-Limbed model over time.
    """

    pair_timeout_s: float = 1.0
    part_voxels: bool = True
    model: LooseLimbedParams = field(default_factory=LooseLimbedParams)


#: Node name → its settings class.
NODE_SETTINGS: dict[str, type] = {
    "camera_ingest": IngestSettings,
    "occupancy_fusion": FusionSettings,
    "decomposition": DecompositionSettings,
    "loose_limbed_model": ModelSettings,
}


@dataclass(frozen=True)
class PipelineConfig:
    """The settings of every node, as one config file gives them."""

    ingest: IngestSettings
    fusion: FusionSettings
    decomposition: DecompositionSettings
    model: ModelSettings
    source: str


def _attribute_docs(cls: type) -> dict[str, str]:
    """``name: text`` entries of the ``Attributes:`` section of a Google-style docstring."""
    doc = inspect.getdoc(cls) or ""
    match = re.search(r"^Attributes:\n((?:[ \t]+.*\n?|\n)*)", doc, re.MULTILINE)
    if not match:
        return {}
    docs: dict[str, str] = {}
    names: list[str] = []
    for line in match.group(1).splitlines():
        # An entry is "name: text" or "a, b: text" at exactly four spaces; deeper lines continue
        # it even when they read like "a phrase: more" (they start with spaces, or hold a space
        # that is not after a comma).
        entry = re.match(r"^ {4}(\w+(?:, \w+)*):\s*(.*)$", line)
        if entry:
            names = [n.strip() for n in entry.group(1).split(",")]
            for n in names:
                docs[n] = entry.group(2)
        elif line.strip() and names:
            for n in names:
                docs[n] += " " + line.strip()
    return docs


def flatten_fields(cls: type, prefix: str = "") -> list[tuple[str, Any, str]]:
    """``(parameter name, default, description)`` of every leaf field of a settings dataclass.

    Fields whose default is ``None`` have no ROS parameter type and are left out.
    """
    docs = _attribute_docs(cls)
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, Any, str]] = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(hints.get(f.name)):
            out += flatten_fields(hints[f.name], f"{prefix}{f.name}.")
        elif default is not None:
            out.append((f"{prefix}{f.name}", default, docs.get(f.name, "")))
    return out


def build_settings(cls: type[T], values: Mapping[str, Any], *, node: str = "") -> T:
    """An instance of ``cls`` from flat parameter values (missing ones keep their default).

    Raises:
        ConfigError: an unknown parameter, or a value the dataclass rejects — naming the node,
            the parameter and the value.
    """
    known = {name for name, _, _ in flatten_fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"{node}: unknown parameter {unknown[0]!r} (known: {sorted(known)})")
    try:
        return _build(cls, values, "")
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{node}: {err}") from None


def _build(cls: type[T], values: Mapping[str, Any], prefix: str) -> T:
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        name = prefix + f.name
        if dataclasses.is_dataclass(hints.get(f.name)):
            kwargs[f.name] = _build(hints[f.name], values, name + ".")
        elif name in values:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            kwargs[f.name] = _coerce(name, values[name], default)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        # A nested dataclass names its own field ("d_half must be ..."); the user wrote the
        # parameter's full name (ingest.background.d_half).
        if not prefix:
            raise
        raise type(err)(f"{prefix}{err}") from None


def _coerce(name: str, value: Any, default: Any) -> Any:
    """The YAML / ROS value in the type of the default (lists → tuples, ints → floats)."""
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{name} must be a list, got {value!r}")
        return tuple(value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if default is not None and not isinstance(value, type(default)):
        raise ValueError(f"{name} must be a {type(default).__name__}, got {value!r}")
    return value


def load_config(path: str | Path | None = None) -> PipelineConfig:
    """Every node's settings from a ``node: ros__parameters:`` YAML file (default: bundled).

    Raises:
        ConfigError: an unreadable file, a section not in that form, or a bad parameter.
    """
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        document = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"config {str(path)!r} cannot be read: {err}") from None
    if not isinstance(document, dict):
        raise ConfigError(f"config {str(path)!r}: expected a mapping of node names")
    sections: dict[str, Mapping[str, Any]] = {}
    for node, body in document.items():
        # A key may carry a namespace or the params file's wildcard (`/**/decomposition`, the
        # form of the bundled file, matches the node in any namespace); one process runs one
        # graph here, so the offline runner reads every such key by its node name.
        node_name = str(node).rsplit("/", 1)[-1]
        if node_name not in NODE_SETTINGS:
            raise ConfigError(
                f"config {str(path)!r}: unknown node {node!r} (known: {sorted(NODE_SETTINGS)})"
            )
        if node_name in sections:
            raise ConfigError(f"config {str(path)!r}: node {node_name!r} is given twice")
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters"), dict):
            raise ConfigError(f"config {str(path)!r}: {node!r} needs a 'ros__parameters' mapping")
        sections[node_name] = _flatten_yaml(body["ros__parameters"])
    try:
        settings = {
            node: build_settings(cls, sections.get(node, {}), node=node)
            for node, cls in NODE_SETTINGS.items()
        }
    except ConfigError as err:
        raise ConfigError(f"config {str(path)!r}: {err}") from None
    return PipelineConfig(
        ingest=settings["camera_ingest"],
        fusion=settings["occupancy_fusion"],
        decomposition=settings["decomposition"],
        model=settings["loose_limbed_model"],
        source=str(path),
    )


def _flatten_yaml(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML mappings → dotted names, as ROS 2 reads a params file."""
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            flat.update(_flatten_yaml(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def check_params_files(args: Sequence[str]) -> None:
    """Check every ``--params-file PATH`` of a ROS command line before rcl reads it (rcl's own
    refusal is a 20-line traceback).

    Raises:
        ConfigError: a params file that does not exist, cannot be read, is not YAML or not a
            mapping of node names — naming the file.
    """
    args = list(args)
    for i, arg in enumerate(args):
        if arg != "--params-file":
            continue
        if i + 1 >= len(args):
            raise ConfigError("--params-file is missing its file name")
        path = Path(args[i + 1])
        if not path.is_file():
            raise ConfigError(f"params file {str(path)!r} does not exist")
        try:
            document = yaml.safe_load(path.read_text())
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"params file {str(path)!r} cannot be read: {err}") from None
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            problem = getattr(err, "problem", None) or "unreadable"
            raise ConfigError(
                f"params file {str(path)!r} is not valid YAML: {problem}{where}"
            ) from None
        if not isinstance(document, dict):
            raise ConfigError(
                f"params file {str(path)!r}: expected a mapping of node names "
                "(`node: ros__parameters: {...}`)"
            )
