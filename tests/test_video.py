"""The video's captions: light text on a dark outline that stays under it, so a long caption
reads on sky and ground alike."""

import numpy as np

from aircatch.experiments.video import label


def test_caption_outline_stays_under_the_text():
    img = np.full((40, 640, 3), 150, np.uint8)
    label(img, "collaborative render  t= 20.0s  grabber: approach  attempts 1")
    grey = img.mean(axis=2)
    light = np.nonzero((grey > 220).any(axis=0))[0]
    dark = np.nonzero((grey < 40).any(axis=0))[0]
    assert light.size and dark.size
    # The outline may stick out by its own pixel or two, not drift along the line.
    assert abs(int(dark[-1]) - int(light[-1])) <= 3 and abs(int(dark[0]) - int(light[0])) <= 3
