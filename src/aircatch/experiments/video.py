"""MP4 output: camera views tiled on one canvas, labelled, encoded with FFmpeg (imageio-ffmpeg
ships its own binary, so nothing needs installing)."""

from __future__ import annotations

from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np

TILE = (320, 240)
MAIN = (640, 480)


def layout(n_tiles: int) -> tuple[tuple[int, int], list[tuple[int, int]]]:
    """Canvas size and the top-left corner of each small tile around a 640x480 main view: two
    beside it, then rows of three below, as many rows as the tiles need."""
    columns = (MAIN[0] + TILE[0]) // TILE[0]
    beside = MAIN[1] // TILE[1]
    spots = [(MAIN[0], i * TILE[1]) for i in range(min(n_tiles, beside))]
    for i in range(n_tiles - len(spots)):
        row, col = divmod(i, columns)
        spots.append((col * TILE[0], MAIN[1] + row * TILE[1]))
    rows_below = -(-max(0, n_tiles - beside) // columns)
    return (MAIN[0] + TILE[0], MAIN[1] + rows_below * TILE[1]), spots


def label(img: np.ndarray, text: str, org=(8, 22), scale=0.55, color=(255, 255, 255)) -> None:
    """Draw text with a dark outline so it reads on sky and on ground.

    The outline is the same 1 px text shifted by a pixel each way: OpenCV's glyph advance grows
    with the stroke thickness, so a thick dark copy would drift away from the light one."""
    x, y = org
    for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1), (0, 2)):
        cv2.putText(img, text, (x + dx, y + dy), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


class TiledVideo:
    """Writes frames made of one main view and any number of small views (RGB uint8 images)."""

    def __init__(self, path: str | Path, n_tiles: int, fps: float) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.size, self.spots = layout(n_tiles)
        self._writer = imageio_ffmpeg.write_frames(
            str(self.path), self.size, fps=fps, codec="libx264", pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p", quality=7, macro_block_size=8, ffmpeg_log_level="error")
        self._writer.send(None)
        self.frames = 0

    def write(self, main: np.ndarray, tiles: list[tuple[str, np.ndarray]], caption: str = "") -> None:
        w, h = self.size
        canvas = np.zeros((h, w, 3), dtype=np.uint8)
        canvas[:MAIN[1], :MAIN[0]] = cv2.resize(main, MAIN, interpolation=cv2.INTER_AREA) \
            if main.shape[:2] != (MAIN[1], MAIN[0]) else main
        for (name, img), (x, y) in zip(tiles, self.spots):
            tile = cv2.resize(img, TILE, interpolation=cv2.INTER_AREA)
            label(tile, name, org=(6, 18), scale=0.45)
            canvas[y:y + TILE[1], x:x + TILE[0]] = tile
        if caption:
            label(canvas, caption)
        self._writer.send(np.ascontiguousarray(canvas))
        self.frames += 1

    def close(self) -> None:
        self._writer.close()
