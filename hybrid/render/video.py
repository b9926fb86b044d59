"""Writing images and videos: MP4 (h264) streamed through mediapy, using the
ffmpeg binary that imageio-ffmpeg ships (no system ffmpeg needed); PNG sheets.
"""

from __future__ import annotations

import pathlib

import mediapy
import numpy as np


def _use_bundled_ffmpeg() -> None:
    import imageio_ffmpeg
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


class VideoSink:
    """Streams frames to an MP4 file: memory stays flat whatever the length."""

    def __init__(self, path, width: int, height: int, fps: int = 30):
        self.path = pathlib.Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"video files are .mp4, got {self.path.name!r}")
        if fps <= 0:
            raise ValueError("fps must be positive")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _use_bundled_ffmpeg()
        self._writer = mediapy.VideoWriter(self.path, shape=(height, width), fps=fps,
                                           codec="h264")
        self._writer.__enter__()
        self.frames = 0

    def add(self, image: np.ndarray) -> None:
        self._writer.add_image(image)
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.__exit__(None, None, None)
            self._writer = None


def write_sheet(path, images: list, gap: int = 6) -> pathlib.Path:
    """Images side by side on white, as one PNG."""
    h = max(im.shape[0] for im in images)
    padded = [np.pad(im, ((0, h - im.shape[0]), (gap // 2, gap // 2), (0, 0)),
                     constant_values=255) for im in images]
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mediapy.write_image(path, np.concatenate(padded, axis=1))
    return path
