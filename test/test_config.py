"""The shared config: the bundled params file, bad values, nodes and runner reading it alike."""

from __future__ import annotations

import pytest

from vgd_ros.config import DEFAULT_CONFIG, NODE_SETTINGS, flatten_fields, load_config
from vgd_ros.errors import ConfigError


def test_bundled_config_loads_and_covers_every_parameter():
    config = load_config()
    assert config.fusion.geometry().shape == (64, 64, 64)
    text = DEFAULT_CONFIG.read_text()
    for cls in NODE_SETTINGS.values():
        for name, _, description in flatten_fields(cls):
            assert description, f"{name} has no description"
            assert f"{name}:" in text, f"{name} missing from {DEFAULT_CONFIG.name}"


def test_fine_profile_halves_the_voxel_and_scales_the_voxel_counts():
    import dataclasses

    default = load_config()
    fine = load_config(DEFAULT_CONFIG.with_name("vgd_fine.yaml"))
    assert fine.fusion.geometry().shape == (128, 128, 128)
    assert fine.fusion.resolution == default.fusion.resolution / 2
    # the same volumes: 8 voxels of the fine grid fill one of the default grid
    d_min = default.decomposition.decomposition.min_voxels
    assert fine.decomposition.decomposition.min_voxels == 8 * d_min
    d_absorb = default.decomposition.decomposition.absorb_voxels
    assert fine.decomposition.decomposition.absorb_voxels == 8 * d_absorb
    d_narrowing = default.decomposition.decomposition.narrowing_min_voxels
    assert fine.decomposition.decomposition.narrowing_min_voxels == 8 * d_narrowing
    # a piece of a one-voxel slice is an area: 4 fine voxels cover one default voxel's face
    d_branch = default.decomposition.decomposition.branch_min_voxels
    assert fine.decomposition.decomposition.branch_min_voxels == 4 * d_branch
    for name in ("new_part_voxels", "min_fit_voxels", "split_piece_voxels"):
        assert getattr(fine.model.model, name) == 8 * getattr(default.model.model, name)
    rescaled = dataclasses.replace(
        fine,
        fusion=dataclasses.replace(fine.fusion, resolution=default.fusion.resolution),
        decomposition=dataclasses.replace(
            fine.decomposition,
            decomposition=dataclasses.replace(
                fine.decomposition.decomposition,
                min_voxels=d_min,
                absorb_voxels=d_absorb,
                narrowing_min_voxels=d_narrowing,
                branch_min_voxels=d_branch,
            ),
        ),
        model=dataclasses.replace(
            fine.model,
            model=dataclasses.replace(
                fine.model.model,
                new_part_voxels=default.model.model.new_part_voxels,
                min_fit_voxels=default.model.model.min_fit_voxels,
                split_piece_voxels=default.model.model.split_piece_voxels,
            ),
        ),
        source=default.source,
    )
    assert rescaled == default  # nothing else differs


@pytest.mark.parametrize("key", ["decomposition", "/decomposition", "/**/decomposition",
                                 "/lab/decomposition"])  # fmt: skip
def test_config_value_is_used(tmp_path, key):
    path = tmp_path / "c.yaml"
    path.write_text(f"{key}:\n  ros__parameters:\n    decomposition.min_voxels: 40\n")
    assert load_config(path).decomposition.decomposition.min_voxels == 40


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("decomposition:\n  ros__parameters:\n    decomposition.min_voxels: 0\n", "min_voxels"),
        ("decomposition:\n  ros__parameters:\n    decomposition.bogus: 1\n", "bogus"),
        ("occupancy_fusion:\n  ros__parameters:\n    resolution: fine\n", "resolution"),
        ("occupancy_fusion:\n  ros__parameters:\n    inputs: [a, a]\n", "inputs must be distinct"),
        ("occupancy_fusion:\n  ros__parameters:\n    resolution: 0.0\n", "resolution must be a"),
        ("occupancy_fusion:\n  ros__parameters:\n    resolution: .nan\n", "resolution must be a"),
        ("occupancy_fusion:\n  ros__parameters:\n    resolution: 0.0005\n", "more than 67108864"),
        (
            "occupancy_fusion:\n  ros__parameters:\n    grid_min: [1.0, -1.0, 0.0]\n",
            "grid_max must exceed grid_min on every axis",
        ),
        (
            "occupancy_fusion:\n  ros__parameters:\n    grid_max: [1.0, .inf, 2.0]\n",
            "grid_max must be 3 finite numbers",
        ),
        ("occupancy_fusion:\n  ros__parameters:\n    inputs: ['']\n", "'' is not a valid ROS"),
        ("occupancy_fusion:\n  ros__parameters:\n    inputs: [a b]\n", "'a b' is not a valid"),
        ("decompositon:\n  ros__parameters: {}\n", "decompositon"),
        ("decomposition:\n  min_voxels: 3\n", "ros__parameters"),
        (
            "decomposition:\n  ros__parameters: {}\n/**/decomposition:\n  ros__parameters: {}\n",
            "'decomposition' is given twice",
        ),
    ],
)
def test_bad_config_names_the_field(tmp_path, body, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(body)
    with pytest.raises(ConfigError, match=needle):
        load_config(path)


def test_a_bad_nested_value_names_the_file_and_the_full_parameter(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("camera_ingest:\n  ros__parameters:\n    ingest.background.d_half: .nan\n")
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert str(caught.value).startswith(
        f"config {str(path)!r}: camera_ingest: ingest.background.d_half must be"
    )


def test_node_reads_the_params_file_like_the_runner(ros_context, tmp_path):
    from vgd_ros.nodes.decomposition import DecompositionNode

    path = tmp_path / "c.yaml"
    path.write_text(
        "decomposition:\n  ros__parameters:\n    decomposition.min_voxels: 33\n"
        "    decomposition.connectivity: 6\n"
    )
    node = DecompositionNode(
        context=ros_context, cli_args=["--ros-args", "--params-file", str(path)]
    )
    try:
        assert node.settings == load_config(path).decomposition
        assert node.settings.decomposition.min_voxels == 33
        descriptor = node.describe_parameter("decomposition.min_voxels")
        assert "voxels" in descriptor.description
        assert descriptor.read_only
    finally:
        node.destroy_node()


@pytest.mark.parametrize("profile", ["vgd.yaml", "vgd_fine.yaml"])
def test_nodes_read_each_bundled_profile_like_the_runner(ros_context, profile):
    from vgd_ros.nodes.camera_ingest import CameraIngestNode
    from vgd_ros.nodes.decomposition import DecompositionNode
    from vgd_ros.nodes.loose_limbed_model import LooseLimbedModelNode
    from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

    path = DEFAULT_CONFIG.with_name(profile)
    config = load_config(path)
    for cls, settings in (
        (CameraIngestNode, config.ingest),
        (OccupancyFusionNode, config.fusion),
        (DecompositionNode, config.decomposition),
        (LooseLimbedModelNode, config.model),
    ):
        # In a namespace: the files' `/**/<node>` keys must reach it there too.
        node = cls(
            context=ros_context,
            namespace="/lab",
            cli_args=["--ros-args", "--params-file", str(path)],
        )
        try:
            assert node.settings == settings, cls.__name__
        finally:
            node.destroy_node()


def test_a_continuation_line_that_reads_like_an_entry_stays_in_the_description():
    import dataclasses

    @dataclasses.dataclass
    class Example:
        """Example.

        Attributes:
            threshold: first line of the description,
                a tight grid: still the description of threshold.
            lo, hi: a shared description.
        """

        threshold: float = 0.5
        lo: int = 0
        hi: int = 1

    docs = {name: doc for name, _, doc in flatten_fields(Example)}
    assert docs["threshold"].endswith("a tight grid: still the description of threshold.")
    assert docs["lo"] == docs["hi"] == "a shared description."
    assert set(docs) == {"threshold", "lo", "hi"}
