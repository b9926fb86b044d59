"""Writing images and videos: MP4 (h264) through the ffmpeg binary that
imageio-ffmpeg ships (no system ffmpeg needed); PNG sheets through mediapy.

The video settings a user gives are checked here, by one table of rules
(:data:`VIDEO_RULES`), before any file is opened. Both kinds of file are
written under a temporary name and renamed when finished
(:mod:`hybrid.outputs`). ffmpeg runs in a session of its own, so a Ctrl-C
at the terminal reaches only our process, which finishes the video cleanly
instead of losing it with the encoder.
"""

from __future__ import annotations

import dataclasses
import pathlib
import subprocess

import numpy as np

from ..outputs import AtomicFile
from ..rules import Choice, InvalidValue, Number, Text, rules_of
from ..rules import field as _f
from .colormap import COLORMAPS


#: the largest image side: MuJoCo's offscreen buffer is made this large
MAX_SIDE = 4096
#: what the skin and muscles are drawn as: the smooth render surfaces carried
#: by the cells, or the cells themselves (:mod:`hybrid.render.stage`)
SURFACES = ("smooth", "cells")


@dataclasses.dataclass(frozen=True)
class VideoSettings:
    """What a video or a still is drawn with (checked by :func:`video_settings`)."""

    width: int = _f(640, Number(16, MAX_SIDE, integer=True, unit="pixels"))
    height: int = _f(480, Number(16, MAX_SIDE, integer=True, unit="pixels"))
    fps: int = _f(30, Number(1, 240, integer=True, unit="frames/s"))
    # side, close or a moving joint's name (checked against the scene's joints:
    # hybrid.render.stage.check_camera)
    camera: str = _f("side", Text(100, min_len=1))
    colormap: str = _f("none", Choice(*COLORMAPS))
    surface: str = _f("smooth", Choice(*SURFACES))


def video_settings(path=None, **given) -> VideoSettings:
    """Checked settings (None values take the defaults; messages name the
    command-line option); with ``path``, also even image sides for MP4 (h264 4:2:0)."""
    rules = rules_of(VideoSettings)
    s = VideoSettings(**{k: rules[k].check(v, f"--{k}") for k, v in given.items()
                         if v is not None})
    if path is not None and pathlib.Path(path).suffix.lower() == ".mp4":
        odd = [k for k in ("width", "height") if getattr(s, k) % 2]
        if odd:
            raise InvalidValue(f"--{odd[0]}", f"--{odd[0]} must be even for an MP4 video "
                                              f"(h264 4:2:0), got {getattr(s, odd[0])}")
    return s


def _encoder_error(path, msg: str) -> OSError:
    """The error of a failed encoder: one the device refused (ffmpeg says
    which) carries its errno, so the command ends as a failed write
    (:data:`hybrid.outputs.EXIT_WRITE`), not as bad input."""
    import errno
    import os
    for code in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG):
        if os.strerror(code) in msg:
            return OSError(code, os.strerror(code), str(path))
    return OSError(f"the video encoder failed on {path}: {msg}")


class VideoSink:
    """Streams RGB frames to an MP4 file: memory stays flat whatever the length.

    ``close()`` finishes the file and renames it into place; ``abort()`` drops
    the temporary file (a previous file of that name stays as it was).
    """

    def __init__(self, path, width: int, height: int, fps: int = 30):
        self.path = pathlib.Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"video files are .mp4, got {self.path.name!r}")
        video_settings(self.path, width=width, height=height, fps=fps)
        import imageio_ffmpeg
        self.shape = (height, width, 3)
        self.file = AtomicFile(self.path)
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-f", "rawvideo",
               "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", str(fps), "-i", "-", "-an",
               # veryfast: 1.4 against medium's 2.4 s of encoding for the knee's 301
               # frames at 640x480 (one core), a file no larger at the same quality
               "-vcodec", "h264", "-preset", "veryfast", "-pix_fmt", "yuv420p", "-f", "mp4",
               "-y", str(self.file.tmp)]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, start_new_session=True)
        self.frames = 0

    def add(self, image: np.ndarray) -> None:
        image = np.ascontiguousarray(image, dtype=np.uint8)
        if image.shape != self.shape:
            raise ValueError(f"video frame of shape {image.shape}, expected {self.shape}")
        try:
            self._proc.stdin.write(image.tobytes())
        except BrokenPipeError:
            raise _encoder_error(self.path, self._last_line(self._proc)) from None
        self.frames += 1

    @staticmethod
    def _last_line(proc) -> str:
        """The encoder's last error line (it has exited or is waited for)."""
        proc.wait()
        msg = proc.stderr.read().decode(errors="replace").strip()
        return msg.splitlines()[-1] if msg else f"exit status {proc.returncode}"

    def close(self) -> pathlib.Path:
        """Finish the video and put it under its name."""
        proc, self._proc = self._proc, None
        if proc is None:
            return self.path
        try:
            proc.stdin.close()
        except BrokenPipeError:
            pass
        if proc.wait() != 0:
            msg = self._last_line(proc)
            self.file.discard()
            raise _encoder_error(self.path, msg)
        proc.stderr.close()
        return self.file.commit()

    def abort(self) -> None:
        """Stop the encoder and drop the temporary file."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
            for s in (self._proc.stdin, self._proc.stderr):
                try:
                    s.close()
                except OSError:
                    pass
            self._proc = None
        self.file.discard()


def write_sheet(path, images: list, gap: int = 6) -> pathlib.Path:
    """Images side by side on white, as one PNG."""
    import mediapy  # here, not at the top: importing it takes ~1 s (IPython, matplotlib)
    h = max(im.shape[0] for im in images)
    padded = [np.pad(im, ((0, h - im.shape[0]), (gap // 2, gap // 2), (0, 0)),
                     constant_values=255) for im in images]
    with AtomicFile(path) as f:
        mediapy.write_image(f.tmp, np.concatenate(padded, axis=1), fmt="png")
    return f.path
