"""vgd bounds on camera frames: the foregrounds the ingest stage segments bound the subject."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vgd_ros.config import load_config
from vgd_ros.core.synthetic.scenes import build_scene
from vgd_ros.io.bounds import find_bounds, write_bounds_params
from vgd_ros.io.synth_bag import write_scene_bag

FRAMES, FPS = 3, 30.0


def test_bounds_of_camera_frames_hold_the_true_parts(tmp_path: Path) -> None:
    bag = write_scene_bag(
        "dancer", tmp_path / "bag", cameras=8, frames=FRAMES, fps=FPS, size=(160, 120),
        seed=2, background_frames=3,
    )  # fmt: skip
    bounds = find_bounds(bag, load_config(), voxel=0.05, margin=0.0)
    scene = build_scene("dancer", duration=FRAMES / FPS)
    corners = [
        part.world_bounds()
        for i in range(FRAMES)
        for part in scene.ground_truth(i / FPS, stamp_ns=i).parts
    ]
    lo = np.min([c[0] for c in corners], axis=0)
    hi = np.max([c[1] for c in corners], axis=0)
    # The true parts' boxes inside the hull's, which is at most a few voxels larger (a visual
    # hull of 8 views, foregrounds of 160x120 images).
    assert np.all(bounds.hull_min <= lo + 0.05)
    assert np.all(bounds.hull_max >= hi - 0.05)
    assert np.all(bounds.hull_min >= lo - 0.35)
    assert np.all(bounds.hull_max <= hi + 0.35)
    params = tmp_path / "bounds.yaml"
    write_bounds_params(params, bounds, base=None, source="test")
    fusion = load_config(params).fusion
    np.testing.assert_allclose(fusion.grid_min, bounds.grid_min, atol=1e-4)
    assert fusion.resolution == 0.05


def test_bounds_keep_the_other_settings_of_a_base_config(tmp_path: Path) -> None:
    from vgd_ros.config import DEFAULT_CONFIG
    from vgd_ros.io.bounds import SubjectBounds

    base = tmp_path / "base.yaml"
    base.write_text(
        DEFAULT_CONFIG.read_text().replace(
            "decomposition.min_voxels: 10", "decomposition.min_voxels: 17"
        )
    )
    corner = np.array([0.5, 2.0, -1.0])
    bounds = SubjectBounds(corner, corner + 1.5, 0.04, 1, corner + 0.1, corner + 1.4)
    params = tmp_path / "bounds.yaml"
    write_bounds_params(params, bounds, base=base, source="test")
    config = load_config(params)
    assert config.decomposition.decomposition.min_voxels == 17
    assert config.fusion.grid_min == (0.5, 2.0, -1.0)
    assert config.fusion.grid_max == (2.0, 3.5, 0.5)
    assert config.fusion.resolution == 0.04
    assert config.ingest == load_config(base).ingest
