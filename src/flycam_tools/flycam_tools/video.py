"""Browser-playable MP4 video: H.264 (libx264 of the PyAV wheels), yuv420p, moov atom first.

OpenCV's FFmpeg build in the opencv-python wheels has no H.264 encoder ('avc1' cannot be
opened, measured); PyAV's wheels bundle FFmpeg with libx264. The file is what browsers and
GitHub play: H.264 in MP4, pixel format yuv420p (needs even frame sizes: odd ones are padded
by one black row/column), ``movflags=+faststart`` (the index before the frames, so playback
starts before the whole file has loaded).

- :class:`H264Writer`: ``with H264Writer(path, width, height, fps) as video: video.write(bgr)``.
- :func:`video_info`: codec, pixel format, size, frame rate and frame count of a video file.
- :func:`read_frames`: the decoded frames (BGR uint8), to check a file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import av
import numpy as np

from flycam_tools.errors import FlycamError

__all__ = ["CODEC", "CRF", "PIXEL_FORMAT", "H264Writer", "VideoInfo", "read_frames", "video_info"]

CODEC = "libx264"
PIXEL_FORMAT = "yuv420p"
CRF = 18
"""x264 constant rate factor: 18 is visually lossless for these frames (sharp 4x-enlarged pixels)."""
PRESET = "medium"


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds: codec name (``h264``), pixel format, size [px], frames per second, frames."""

    codec: str
    pixel_format: str
    width: int
    height: int
    fps: float
    frames: int


class H264Writer:
    """Writes BGR uint8 frames of one size into an H.264 MP4 (see the module docstring)."""

    def __init__(self, path: str | os.PathLike[str], width: int, height: int, fps: float) -> None:
        """Open ``path`` for frames of ``width`` x ``height`` px at ``fps`` frames per second."""
        if width <= 0 or height <= 0:
            raise ValueError(f"video size must be positive, got {width}x{height} px")
        self.path = Path(path)
        self.width, self.height = width, height
        self.frames = 0
        try:
            self._container: Any = av.open(str(self.path), mode="w", options={"movflags": "+faststart"})
            stream: Any = self._container.add_stream(CODEC, rate=Fraction(fps).limit_denominator(1001))
        except (av.FFmpegError, OSError, ValueError) as err:
            raise FlycamError(f"{self.path}: cannot open an H.264 video writer: {err}") from err
        stream.width = width + width % 2
        stream.height = height + height % 2
        stream.pix_fmt = PIXEL_FORMAT
        stream.options = {"crf": str(CRF), "preset": PRESET}
        self._stream = stream

    def write(self, frame_bgr: np.ndarray[Any, np.dtype[np.uint8]]) -> None:
        """Append one frame (H, W, 3) BGR uint8 of the writer's size."""
        if frame_bgr.shape != (self.height, self.width, 3) or frame_bgr.dtype != np.uint8:
            raise ValueError(f"frame must be ({self.height}, {self.width}, 3) uint8, got {frame_bgr.shape} "
                             f"{frame_bgr.dtype}")
        padded = np.zeros((self._stream.height, self._stream.width, 3), dtype=np.uint8)
        padded[: self.height, : self.width] = frame_bgr
        frame = av.VideoFrame.from_ndarray(padded, format="bgr24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and finish the file."""
        if self._container is None:
            return
        try:
            for packet in self._stream.encode():
                self._container.mux(packet)
        finally:
            self._container.close()
            self._container = None

    def __enter__(self) -> H264Writer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> Literal[False]:
        self.close()
        return False


def video_info(path: str | os.PathLike[str]) -> VideoInfo:
    """Codec, pixel format, size, frame rate and number of frames (decoded and counted) of a video file."""
    try:
        with av.open(str(path)) as container:
            stream: Any = container.streams.video[0]
            codec = str(stream.codec_context.name)
            pixel_format = str(stream.codec_context.pix_fmt)
            width, height = int(stream.codec_context.width), int(stream.codec_context.height)
            fps = float(stream.average_rate) if stream.average_rate else 0.0
            frames = sum(1 for _ in container.decode(stream))
    except (av.FFmpegError, OSError, IndexError) as err:
        raise FlycamError(f"{path}: not a readable video: {err}") from err
    return VideoInfo(codec, pixel_format, width, height, fps, frames)


def read_frames(path: str | os.PathLike[str]) -> Iterator[np.ndarray[Any, np.dtype[np.uint8]]]:
    """The frames of a video file, decoded, as (H, W, 3) BGR uint8 arrays."""
    with av.open(str(path)) as container:
        for frame in container.decode(video=0):
            yield np.asarray(frame.to_ndarray(format="bgr24"), dtype=np.uint8)
