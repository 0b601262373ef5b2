"""The video's canvas and captions: every small view gets its own place beside or below the main
one, and light text on a dark outline that stays under it reads on sky and ground alike."""

import numpy as np
import pytest

from aircatch.experiments.video import MAIN, TILE, label, layout


@pytest.mark.parametrize("n_tiles", range(9))
def test_every_small_view_has_its_own_place_on_the_canvas(n_tiles):
    (w, h), spots = layout(n_tiles)
    assert len(spots) == n_tiles
    painted = np.zeros((h, w), int)
    painted[:MAIN[1], :MAIN[0]] += 1
    for x, y in spots:
        painted[y:y + TILE[1], x:x + TILE[0]] += 1
    assert painted.max() == 1 and painted.sum() == MAIN[0] * MAIN[1] + n_tiles * TILE[0] * TILE[1]
    # No empty row of tiles at the bottom.
    assert h == MAIN[1] or max(y for _, y in spots) + TILE[1] == h


def test_caption_outline_stays_under_the_text():
    img = np.full((40, 640, 3), 150, np.uint8)
    label(img, "collaborative render  t= 20.0s  grabber: approach  attempts 1")
    grey = img.mean(axis=2)
    light = np.nonzero((grey > 220).any(axis=0))[0]
    dark = np.nonzero((grey < 40).any(axis=0))[0]
    assert light.size and dark.size
    # The outline may stick out by its own pixel or two, not drift along the line.
    assert abs(int(dark[-1]) - int(light[-1])) <= 3 and abs(int(dark[0]) - int(light[0])) <= 3
