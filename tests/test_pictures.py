"""The side-by-side GIF: panels at least 320 px wide, and the 2 MB cap taken out of the
clip's frame rate and length, never out of the panel size."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from npcskills.evaluate import pictures


def clip(rng: np.random.Generator, frames: int, size: tuple[int, int] = (240, 320)) -> list:
    """Noise frames: the worst case for GIF compression."""
    return [rng.integers(0, 255, (*size, 3), dtype=np.uint8) for _ in range(frames)]


def test_panels_are_320_px_wide_three_to_a_row() -> None:
    rng = np.random.default_rng(0)
    clips = [clip(rng, 4), clip(rng, 3), clip(rng, 4, (110, 160)), clip(rng, 2), clip(rng, 4)]
    frames = pictures.side_by_side(clips, [f"skill {z}" for z in range(5)])
    assert len(frames) == 4  # the longest clip; shorter ones hold their last frame
    assert frames[0].shape == (2 * 240, 3 * pictures.PANEL_WIDTH, 3)  # 5 panels: 3 + 2
    assert pictures.PANEL_WIDTH >= 320
    # a panel at its own size is its frame unchanged (below the label)
    assert np.array_equal(frames[0][20:240, 320:640], clips[1][0][20:])
    assert np.array_equal(frames[3][20:240, 320:640], clips[1][2][20:])  # held last frame
    assert (frames[0][240:, 640:] == 255).all()  # the empty sixth cell
    small = frames[0][:220, 640:960]  # a 160 px frame scaled up to 320, not left small
    assert small.shape[1] == 320 and small[20:].std() > 0


def test_the_byte_cap_shortens_the_clip_not_the_panels() -> None:
    rng = np.random.default_rng(1)
    size = (48, 320)  # short panels keep the test fast; the width is what counts
    frames = pictures.side_by_side([clip(rng, 9, size), clip(rng, 9, size)], ["0", "1"])
    one = len(pictures.gif_bytes(frames[:1], keep_size=True))  # one frame's bytes
    cap = 3 * one  # room for about 3 of the 9 frames
    data = pictures.gif_bytes(frames, max_bytes=cap, keep_size=True)
    assert len(data) <= cap
    with Image.open(io.BytesIO(data)) as gif:
        assert gif.size == (2 * pictures.PANEL_WIDTH, 48)  # the panels kept their size
        assert gif.n_frames <= 3
