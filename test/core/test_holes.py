"""Small enclosed holes of a foreground are filled; gaps open to the background are kept."""

from __future__ import annotations

import numpy as np

from vgd_ros.core.ingest.holes import fill_small_holes


def figure() -> np.ndarray:
    """A body (levels 230) with two legs apart under it, on a background of level 3."""
    levels = np.full((60, 80), 3, np.uint8)
    levels[10:35, 20:60] = 230  # torso
    levels[35:55, 20:32] = 230  # left leg
    levels[35:55, 48:60] = 230  # right leg: the gap between the legs is open below
    return levels


def test_an_enclosed_hole_is_filled_and_the_open_gap_kept() -> None:
    levels = figure()
    holed = levels.copy()
    holed[20:24, 30:34] = 10  # 16 pixels inside the torso
    holed[12:14, 50:52] = 140  # foreground still: not a hole
    filled = fill_small_holes(holed, max_area=30)
    assert np.all(filled[20:24, 30:34] == 255)
    np.testing.assert_array_equal(filled[35:55, 32:48], levels[35:55, 32:48])  # the legs' gap
    np.testing.assert_array_equal(filled[holed != 10], holed[holed != 10])


def test_a_hole_larger_than_the_limit_stays() -> None:
    holed = figure()
    holed[15:25, 30:40] = 0  # 100 pixels
    np.testing.assert_array_equal(fill_small_holes(holed, max_area=99), holed)
    assert np.all(fill_small_holes(holed, max_area=100)[15:25, 30:40] == 255)


def test_a_hole_reaching_the_edge_of_the_foreground_box_is_open() -> None:
    # A notch cut into the torso's top edge touches the background outside: not a hole.
    holed = figure()
    holed[10:13, 38:42] = 0
    np.testing.assert_array_equal(fill_small_holes(holed, max_area=30), holed)


def test_nothing_to_fill_returns_the_input_itself_and_a_read_only_view_is_not_written() -> None:
    levels = figure()
    assert fill_small_holes(levels, max_area=30) is levels
    view = levels.copy()
    view[20:22, 30:32] = 0
    view.flags.writeable = False
    filled = fill_small_holes(view, max_area=30)
    assert filled is not view
    assert np.all(filled[20:22, 30:32] == 255)
    assert fill_small_holes(np.zeros((8, 8), np.uint8), max_area=30).max() == 0


def test_specks_of_false_foreground_around_the_subject_change_nothing_else() -> None:
    # Isolated foreground specks over the whole image (the background model's false alarms)
    # must neither stop the body's hole from being filled nor be filled around themselves.
    rng = np.random.default_rng(2)
    levels = np.full((240, 320), 3, np.uint8)
    levels[60:200, 130:190] = 230
    specks = rng.random(levels.shape) < 0.01
    levels[specks] = 200
    holed = levels.copy()
    holed[100:104, 150:154] = 0
    filled = fill_small_holes(holed, max_area=30)
    assert np.all(filled[100:104, 150:154] == 255)
    changed = filled != holed
    assert changed.sum() == 16
