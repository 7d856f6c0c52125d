"""Pictures of a run: the model read back from its message, the model view, the contact sheet."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vgd_ros.conversions.model import model_from_msg, model_to_msg
from vgd_ros.core.model.state import ConnectionState, ModelState, PartState
from vgd_ros.core.types import GridGeometry, LabelledVoxels, OccupancyGrid
from vgd_ros.pictures import caption, contact_sheet, draw_model


def _part(part_id: int, position, rotation) -> PartState:
    return PartState(
        id=part_id, group=0, semi_axes=np.array([0.2, 0.05, 0.04]),
        position=np.asarray(position, float), rotation=rotation,
        covariance=np.diag(np.arange(1.0, 7.0)) * 1e-4, velocity=np.array([0.1, 0.0, -0.2]),
        observation_count=7, frames_missing=1,
    )  # fmt: skip


def _model() -> ModelState:
    turn = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    parts = (_part(3, [0.0, 0.0, 1.0], np.eye(3)), _part(8, [0.4, 0.0, 1.0], turn))
    link = ConnectionState(
        part_a=3, part_b=8, joint_in_a=np.array([0.2, 0, 0]), joint_in_b=np.array([-0.2, 0, 0]),
        joint_world=np.array([0.2, 0.0, 1.0]), joint_residual=0.01, relative_rotation=turn,
        relative_translation=np.array([0.4, 0, 0]), relative_covariance=np.eye(6) * 1e-3,
        probability=0.9, observation_count=6, support=5,
    )  # fmt: skip
    return ModelState(
        stamp_ns=1_700_000_000_500_000_000, frame_count=9, parts=parts, connections=(link,),
        association=(3, 8),
    )  # fmt: skip


def test_a_model_read_back_from_its_message_is_the_model_less_what_it_does_not_carry() -> None:
    state = _model()
    back = model_from_msg(model_to_msg(state, frame_id="world"))
    assert (back.stamp_ns, back.frame_count, back.association) == (state.stamp_ns, 9, ())
    for got, want in zip(back.parts, state.parts, strict=True):
        assert (got.id, got.group, got.observation_count, got.frames_missing) == (
            want.id, want.group, want.observation_count, want.frames_missing,
        )  # fmt: skip
        for field in ("semi_axes", "position", "rotation", "covariance", "velocity"):
            np.testing.assert_allclose(getattr(got, field), getattr(want, field), atol=1e-12)
    (got,), (want,) = back.connections, state.connections
    assert (got.part_a, got.part_b, got.observation_count, got.support) == (3, 8, 6, 0)
    for field in ("joint_in_a", "joint_in_b", "joint_world", "relative_rotation",
                  "relative_translation", "relative_covariance"):  # fmt: skip
        np.testing.assert_allclose(getattr(got, field), getattr(want, field), atol=1e-12)
    assert (got.joint_residual, got.probability) == (want.joint_residual, want.probability)


def _empty_grid() -> OccupancyGrid:
    geometry = GridGeometry(np.array([-1.0, -1.0, 0.0]), resolution=0.05, shape=(40, 40, 40))
    return OccupancyGrid(
        stamp_ns=0, geometry=geometry, probability=np.zeros((40, 40, 40), np.float32),
        threshold=0.5,
    )  # fmt: skip


def test_the_model_view_draws_each_part_in_its_colour_and_the_connection_as_lines() -> None:
    state = _model()
    # Seen from the front (looking along +y), the parts lie side by side along x.
    view = draw_model(_empty_grid(), state, azimuth_deg=0.0, elevation_deg=0.0)
    unlinked = draw_model(
        _empty_grid(), ModelState(0, 1, state.parts, (), ()), azimuth_deg=0.0, elevation_deg=0.0
    )
    white = np.all(view == 255, axis=2)
    assert white.sum() > np.all(unlinked == 255, axis=2).sum() + 20  # the two joint lines
    background = unlinked[0, 0]
    coloured = np.any(unlinked != background, axis=2)
    left, right = coloured[:, : view.shape[1] // 2 + 2], coloured[:, view.shape[1] // 2 + 2 :]
    assert left.sum() > 50  # one part on each side of the joint
    assert right.sum() > 50


def test_the_model_view_colours_the_voxels_by_part() -> None:
    from vgd_ros.conversions.parts import PALETTE

    state = _model()
    # A row of voxels along x: the left half part 3, the right half none.
    x = np.arange(-0.3, 0.7, 0.05)
    points = np.stack([x, np.zeros_like(x), np.full_like(x, 1.0)], axis=1)
    labels = np.where(x < 0.2, 3, -1)
    voxels = LabelledVoxels(0, points, labels, 0.05)
    view = draw_model(_empty_grid(), state, voxels, azimuth_deg=0.0, elevation_deg=0.0)
    r, g, b = PALETTE[3 % len(PALETTE)]
    hue = np.array([b, g, r]) / max(r, g, b)  # the part's colour, at any shade
    pixels = view.reshape(-1, 3).astype(float)
    bright = pixels.max(axis=1) > 60
    tinted = np.all(np.abs(pixels[bright] / pixels[bright].max(axis=1)[:, None] - hue) < 0.08, 1)
    assert tinted.sum() > 30
    # The unlabelled voxels: shaded grey, neither the white joint lines nor the background.
    grey = np.all(pixels[bright] == pixels[bright][:, :1], axis=1) & (pixels[bright, 0] < 250)
    assert grey.sum() > 30


def test_contact_sheet_leaves_none_tiles_empty_and_captions_are_drawn() -> None:
    red = np.zeros((60, 80, 3), np.uint8)
    red[..., 2] = 200
    sheet = contact_sheet([caption(red, "t = 0.50 s"), None, red], columns=2, width=80)
    assert sheet.shape == (120, 160, 3)
    assert not sheet[:60, 80:].any()  # the None tile
    assert np.all(sheet[60:, :80] == red)  # the third image starts the second row
    top = sheet[:20, :80]
    assert np.any(np.all(top == 255, axis=2))  # caption text in white


def test_each_row_of_the_contact_sheet_is_as_tall_as_its_tallest_tile() -> None:
    square = np.full((80, 80, 3), 100, np.uint8)
    wide = np.full((60, 80, 3), 200, np.uint8)  # 4:3, as the camera images
    sheet = contact_sheet([square, square, wide, wide], columns=2, width=80)
    assert sheet.shape == (80 + 60, 160, 3)
    assert np.all(sheet[80:] == 200)  # no empty band under the camera row
