"""Camera footage as a stream of frames with their times: video files, image sequences, cameras.

:func:`open_footage` turns what the user named into a :class:`Footage`:

- a **video file**, whatever PyAV (FFmpeg) decodes: MP4/MOV, MKV, AVI, ... with H.264, FFV1,
  MJPEG, ... Each frame's time is its presentation time (``pts * time_base``, seconds, as the
  container gives it), so a variable frame rate needs nothing special. A frame that does not
  decode is skipped and counted (``decode_errors``); a frame without a presentation time gets
  the previous one plus the nominal period (``timestamps_estimated``); a frame whose time is
  not later than the previous frame's is skipped and counted (``timestamp_errors``).
- an **image sequence**: a folder (every image file in it, in natural order: ``f2`` before
  ``f10``) or a glob pattern. Frame ``i`` is at ``i / fps``. Every file's size is read from its
  header before the first frame is used, so a sequence of mixed sizes is refused up front.
- a **live camera**: a device index (``0``) or device path (``/dev/video0``), through OpenCV's
  ``VideoCapture``. Each frame's time is the capture clock (the driver's buffer timestamp,
  ``CAP_PROP_POS_MSEC``, where it gives one; else the monotonic clock when the frame was
  read), from the first frame's; ``duration`` ends the capture.

Every source yields :class:`FootageFrame` (index, time, image) in order; grey sources give
``(H, W)`` uint8 images, colour ones ``(H, W, 3)`` BGR (as the simulated sensor's ``bgr``
output). YUV video is read as its luma plane (the grey image), scaled from the limited
(16-235) to the full range unless the stream says it is full range. Gaps in the times (frames
the camera or a variable-frame-rate encoder dropped) are counted afterwards by
:func:`count_gaps`.

Bad input raises :class:`FootageError` (one line, exit code 2): a file that is not a video, a
truncated file (checked from the container's own sizes before decoding, for MP4/MOV, Matroska
and AVI, and by a decode that stops before the end), a video without frames, a device that
does not open, an image sequence of mixed sizes.
"""

from __future__ import annotations

import contextlib
import glob
import math
import queue
import re
import struct
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmrlab.experiments.errors import ScenarioError

#: Image file suffixes of an image sequence (what OpenCV reads).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm", ".pnm", ".tif", ".tiff")
#: A gap is an interval between two frames longer than this many nominal periods.
GAP_FACTOR = 1.5
#: Frames decoded ahead of the one being processed (a bounded queue: memory stays small).
PREFETCH = 8


class FootageError(ScenarioError):
    """Footage that cannot be used: not a video, truncated, no frames, a device that does not
    open, mixed image sizes (exit code 2)."""


@dataclass(frozen=True)
class FootageFrame:
    """One frame of footage.

    Attributes
    ----------
    index : int
        Position of the frame in the source, from 0: the decoded frame's count (video), the
        file's position in the sequence (images), the captured frame's count (camera). Frames
        skipped as undecodable take no index.
    t : float
        Time of the frame, s: presentation time (video), ``index / fps`` (images), capture
        clock since the first frame (camera), or the time a timestamps table gives.
    image : ndarray of shape (H, W) or (H, W, 3), uint8
        Grey, or BGR.
    """

    index: int
    t: float
    image: np.ndarray


@dataclass
class FootageCounts:
    """What went wrong while reading, counted (never raised).

    Attributes
    ----------
    decoded : int
        Frames handed out.
    decode_errors : int
        Frames (packets, image files, camera reads) that could not be decoded and were skipped.
    timestamp_errors : int
        Frames skipped because their time was not later than the previous frame's.
    timestamps_estimated : int
        Frames without a presentation time, given the previous time plus the nominal period.
    """

    decoded: int = 0
    decode_errors: int = 0
    timestamp_errors: int = 0
    timestamps_estimated: int = 0


@dataclass
class Footage:
    """A source of frames (use :func:`open_footage`).

    Attributes
    ----------
    kind : str
        ``"video"``, ``"images"`` or ``"camera"``.
    name : str
        The source as the user named it (for messages).
    width, height : int
        Image size, pixels.
    fps : float or None
        Nominal frame rate, frames/s (the container's, the sequence's, the camera's), if known.
    expected_frames : int or None
        Frames the source should give (for a progress bar), if known.
    counts : FootageCounts
    description : str
        Container and codec (``"matroska,webm ffv1 gray"``), or the sequence's or device's.
    """

    kind: str
    name: str
    width: int
    height: int
    fps: float | None
    expected_frames: int | None
    description: str = ""
    counts: FootageCounts = field(default_factory=FootageCounts)
    _frames: Iterator[FootageFrame] | None = field(default=None, repr=False)
    _close: object = field(default=None, repr=False)

    def frames(self) -> Iterator[FootageFrame]:
        """The frames, in order (one pass)."""
        if self._frames is None:
            raise FootageError(f"footage {self.name}: its frames were read already")
        frames, self._frames = self._frames, None
        return frames

    def close(self) -> None:
        """Release the file or device (idempotent)."""
        close, self._close = self._close, None
        if callable(close):
            close()


def is_device(source: str) -> bool:
    """Whether ``source`` names a live camera: a device index (``0``) or a path under /dev/."""
    return source.strip().isdigit() or source.startswith("/dev/")


def open_footage(
    source: str,
    *,
    fps: float | None = None,
    duration: float | None = None,
    timestamps: np.ndarray | None = None,
    size: tuple[int, int] | None = None,
    capture=None,
) -> Footage:
    """Open a video file, image sequence or live camera (see the module docstring).

    Parameters
    ----------
    source : str
        Video file, image file, folder of images, glob pattern, device index or device path.
    fps : float, optional
        Frame rate of an image sequence, frames/s (required for one).
    duration : float, optional
        Seconds to capture from a live camera (default: until the caller stops reading), or
        to read from a file (from its first frame's time).
    timestamps : ndarray of shape (N,), optional
        Exact frame times, s, replacing the source's: a video frame takes the one nearest to
        its presentation time (within a quarter of a period), the ``i``-th image the ``i``-th.
    size : (width, height), optional
        Asked of a live camera (the camera file's), checked by the caller.
    capture : callable, optional
        ``capture(device) -> cv2.VideoCapture``-like object (tests stand in a fake camera).

    Raises
    ------
    FootageError
    """
    if is_device(source):
        if timestamps is not None:
            raise FootageError(f"--timestamps is for files, not for the live camera {source}")
        return _open_camera(source, duration, size, capture)
    path = Path(source)
    if path.is_dir() or (not path.exists() and glob.has_magic(source)):
        return _open_images(source, fps, duration, timestamps)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return _open_images(source, fps, duration, timestamps)
    return _open_video(path, duration, timestamps)


# ------------------------------------------------------------------------------------------
# Video files
# ------------------------------------------------------------------------------------------


def check_complete(path: Path) -> None:
    """Refuse a video file cut short, from its container's own sizes (MP4/MOV boxes, the
    Matroska segment, the AVI RIFF chunk), before anything is decoded. Other containers, and
    sizes the container leaves open (a live-written Matroska segment), pass."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(64)
        if len(head) >= 12 and head[:4] == b"RIFF" and head[8:12] in (b"AVI ", b"AVIX"):
            (riff,) = struct.unpack("<I", head[4:8])
            if 8 + riff > size:
                raise FootageError(
                    f"video {path} is truncated: its RIFF chunk needs {8 + riff} bytes, the "
                    f"file has {size}"
                )
            return
        if head[:4] == b"\x1a\x45\xdf\xa3":
            _check_matroska(fh, path, size)
            return
        if len(head) >= 8 and head[4:8] in (b"ftyp", b"moov", b"mdat", b"free", b"wide"):
            _check_mp4(fh, path, size)


def _check_mp4(fh, path: Path, size: int) -> None:
    offset, boxes = 0, []
    while offset + 8 <= size:
        fh.seek(offset)
        head = fh.read(16)
        (box, kind) = struct.unpack(">I4s", head[:8])
        if box == 1 and len(head) == 16:
            (box,) = struct.unpack(">Q", head[8:16])
        elif box == 0:
            box = size - offset  # to the end of the file
        if box < 8:
            return  # not a box structure we understand: FFmpeg decides
        name = kind.decode("latin-1")
        if offset + box > size:
            raise FootageError(
                f"video {path} is truncated: its '{name}' box needs {offset + box} bytes, the "
                f"file has {size}"
            )
        boxes.append(name)
        offset += box
    if "moov" not in boxes and "moof" not in boxes:
        raise FootageError(
            f"video {path} is truncated: it has no 'moov' index box (a recording that was "
            "not finished)"
        )


def _vint(fh, keep_marker: bool) -> tuple[int | None, int]:
    """A Matroska variable-length integer: (value or None if all ones, its length)."""
    first = fh.read(1)
    if not first:
        raise EOFError
    b = first[0]
    length = 1
    while length <= 8 and not b & (0x80 >> (length - 1)):
        length += 1
    if length > 8:
        raise ValueError("bad EBML number")
    rest = fh.read(length - 1)
    if len(rest) != length - 1:
        raise EOFError
    value = b if keep_marker else b & (0xFF >> length)
    for c in rest:
        value = (value << 8) | c
    if not keep_marker and value == (1 << (7 * length)) - 1:
        return None, length
    return value, length


def _check_matroska(fh, path: Path, size: int) -> None:
    try:
        fh.seek(0)
        offset = 0
        while offset < size:
            fh.seek(offset)
            element, n_id = _vint(fh, keep_marker=True)
            body, n_size = _vint(fh, keep_marker=False)
            start = offset + n_id + n_size
            if body is None:
                return  # unknown size (a live-written file): nothing to check against
            if start + body > size:
                what = "segment" if element == 0x18538067 else "header"
                raise FootageError(
                    f"video {path} is truncated: its Matroska {what} needs {start + body} "
                    f"bytes, the file has {size}"
                )
            if element == 0x18538067:
                return
            offset = start + body
    except (EOFError, ValueError):
        raise FootageError(f"video {path} is truncated: its Matroska header is cut") from None


def _open_video(path: Path, duration: float | None, timestamps: np.ndarray | None) -> Footage:
    import av

    quiet_ffmpeg()
    if path.is_dir():
        raise FootageError(f"video {path} is a folder")
    if not path.exists():
        raise FootageError(f"video {path} does not exist")
    if path.stat().st_size == 0:
        raise FootageError(f"video {path} is an empty file")
    check_complete(path)
    try:
        container = av.open(str(path))
    except av.error.FFmpegError as exc:
        raise FootageError(
            f"cannot read {path}: not a video FFmpeg reads, or corrupt ({_reason(exc)})"
        ) from None
    try:
        if not container.streams.video:
            raise FootageError(f"{path} has no video stream")
        stream = container.streams.video[0]
        ctx = stream.codec_context
        if not ctx.width or not ctx.height:
            raise FootageError(f"video {path}: its frame size is unknown (no decodable frame)")
        # Slice threads only: a frame thread would report a damaged frame's errors while
        # decoding a later one (the reader runs beside the vision step anyway).
        stream.thread_type = "SLICE"
        rate = stream.guessed_rate or stream.average_rate
        nominal = float(rate) if rate else None
        expected = stream.frames or None
        if expected is None and container.duration and nominal:
            expected = max(int(round(container.duration / 1e6 * nominal)), 1)
        description = f"{container.format.name} {ctx.name} {ctx.format.name if ctx.format else ''}"
    except BaseException:
        container.close()
        raise
    footage = Footage(
        "video",
        str(path),
        int(ctx.width),
        int(ctx.height),
        nominal,
        expected,
        description.strip(),
    )
    table = None if timestamps is None else _TimeTable(timestamps, nominal, str(path))
    footage._frames = _video_frames(container, stream, footage, duration, table)
    footage._close = container.close
    return footage


def quiet_ffmpeg() -> None:
    """FFmpeg's messages are not printed (nor sent to Python's logging) but its errors are
    still counted (``av.logging.get_last_error``): how a frame that decodes with errors
    (a slice CRC mismatch, concealed) is recognised."""
    import logging

    import av

    av.logging.set_level(av.logging.FATAL)
    logger = logging.getLogger("libav")
    if not any(isinstance(h, logging.NullHandler) for h in logger.handlers):
        # Another part may lower the level again (the recording's encoder): its messages
        # still never reach the terminal through logging's last-resort handler.
        logger.addHandler(logging.NullHandler())


def _reason(exc) -> str:
    return " ".join(str(getattr(exc, "strerror", None) or exc).split())[:200]


def _video_frames(container, stream, footage: Footage, duration, table) -> Iterator[FootageFrame]:
    import av

    counts = footage.counts
    period = 1.0 / footage.fps if footage.fps else None
    last_t = -math.inf
    t_first = None
    decoded = 0  # frames out of the decoder, also those skipped for their times
    ended_early = None
    packets = container.demux(stream)
    while True:
        try:
            packet = next(packets)
        except StopIteration:
            break
        except av.error.FFmpegError as exc:
            ended_early = exc
            break
        errors = av.logging.get_last_error()[0]
        try:
            frames = packet.decode()
        except av.error.FFmpegError:
            counts.decode_errors += 1
            continue
        if frames and av.logging.get_last_error()[0] != errors:
            # Decoded with errors (the decoder concealed them): not an image to measure.
            counts.decode_errors += len(frames)
            continue
        for frame in frames:
            if frame.width != footage.width or frame.height != footage.height:
                raise FootageError(
                    f"video {footage.name}: frame {decoded} is {frame.width}x{frame.height}, "
                    f"the stream's first frames are {footage.width}x{footage.height}"
                )
            t = frame.time
            decoded += 1
            if t is None:
                if period is None or not math.isfinite(last_t):
                    t = 0.0 if not math.isfinite(last_t) else last_t + 1.0 / 30.0
                else:
                    t = last_t + period
                counts.timestamps_estimated += 1
            if table is not None:
                t = table.match(float(t))
            if not t > last_t:
                counts.timestamp_errors += 1
                continue
            if t_first is None:
                t_first = t
            if duration is not None and t - t_first > duration:
                return
            last_t = t
            out = FootageFrame(counts.decoded, float(t), frame_image(frame))
            counts.decoded += 1
            yield out
    if ended_early is not None:
        raise FootageError(
            f"video {footage.name} ends early, after {counts.decoded} frames: "
            f"{_reason(ended_early)} (truncated or corrupt)"
        )
    if counts.decoded == 0:
        raise FootageError(f"video {footage.name} has no frames that decode")
    if footage.expected_frames and stream.frames and decoded < stream.frames - counts.decode_errors:
        raise FootageError(
            f"video {footage.name} is truncated: {decoded} of its {stream.frames} frames decoded"
        )


#: Limited (16-235) to full range luma.
_FULL_RANGE = np.clip(np.round((np.arange(256) - 16) * (255.0 / 219.0)), 0, 255).astype(np.uint8)
#: Colour formats read as BGR (kept exactly: the simulated sensor's ``bgr`` output).
_RGB_FORMATS = ("bgr0", "bgra", "bgr24", "rgb24", "rgba", "rgb0", "0rgb", "argb", "gbrp")


def frame_image(frame) -> np.ndarray:
    """A decoded ``av.VideoFrame`` as the image the vision takes: grey ``(H, W)`` for grey and
    YUV video (the luma plane, full range), BGR ``(H, W, 3)`` for RGB video; uint8."""
    fmt = frame.format.name
    if fmt == "gray":
        return frame.to_ndarray()
    if fmt in _RGB_FORMATS:
        return frame.to_ndarray(format="bgr24")
    planar_8bit = fmt.startswith(("yuv", "yuvj", "nv12", "nv21")) and not fmt.endswith(("le", "be"))
    if planar_8bit and not fmt.startswith(("yuyv", "uyvy", "yvyu")):
        plane = frame.planes[0]
        luma = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
        luma = luma[: frame.height, : frame.width]
        full = fmt.startswith("yuvj") or int(frame.color_range or 0) == 2  # AVCOL_RANGE_JPEG
        if full:
            return np.ascontiguousarray(luma)
        import cv2

        return cv2.LUT(luma, _FULL_RANGE)
    return frame.to_ndarray(format="gray")


class _TimeTable:
    """Exact frame times: a frame takes the one nearest to its presentation time."""

    def __init__(self, times: np.ndarray, fps: float | None, name: str):
        self.times = np.asarray(times, dtype=np.float64)
        d = np.diff(self.times)
        self.tolerance = 0.25 * (float(np.median(d)) if len(d) else (1.0 / (fps or 30.0)))
        self.name = name

    def match(self, t: float) -> float:
        i = int(np.searchsorted(self.times, t))
        best = min(
            (j for j in (i - 1, i) if 0 <= j < len(self.times)),
            key=lambda j: abs(self.times[j] - t),
        )
        if abs(self.times[best] - t) > max(self.tolerance, 1e-3):
            raise FootageError(
                f"--timestamps: no time within {1e3 * self.tolerance:.1f} ms of the frame at "
                f"{t:.6f} s of {self.name} (nearest {self.times[best]:.6f} s)"
            )
        return float(self.times[best])


# ------------------------------------------------------------------------------------------
# Image sequences
# ------------------------------------------------------------------------------------------


def _natural_key(path: Path):
    return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", path.name)]


def _image_files(source: str) -> list[Path]:
    path = Path(source)
    if path.is_dir():
        files = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    elif path.is_file():
        files = [path]
    else:
        files = [Path(p) for p in glob.glob(source) if Path(p).is_file()]
    return sorted(files, key=lambda p: (str(p.parent), _natural_key(p)))


def _open_images(source: str, fps, duration, timestamps) -> Footage:
    from wmrlab.experiments.cli.locate import image_size_from_header

    files = _image_files(source)
    if not files:
        raise FootageError(
            f"image sequence {source} has no image files ({', '.join(IMAGE_SUFFIXES)})"
        )
    if fps is None and timestamps is None:
        raise FootageError(f"image sequence {source}: its frame rate is unknown, give --fps")
    if timestamps is not None and len(timestamps) < len(files):
        raise FootageError(
            f"--timestamps has {len(timestamps)} times for the {len(files)} images of {source}"
        )
    sizes = []
    for f in files:
        try:
            with open(f, "rb") as fh:
                sizes.append(image_size_from_header(fh.read(65536)))
        except OSError as exc:
            raise FootageError(f"image {f} cannot be read ({exc.strerror or exc})") from None
    known = [(f, s) for f, s in zip(files, sizes, strict=True) if s is not None]
    if known:
        first, (w, h) = known[0]
        for f, s in known[1:]:
            if s != (w, h):
                raise FootageError(
                    f"image sequence {source} has mixed sizes: {f.name} is {s[0]}x{s[1]}, "
                    f"{first.name} is {w}x{h}"
                )
    else:
        image = _read_image(files[0])
        h, w = image.shape[:2]
    n = len(files)
    if duration is not None and fps:
        n = min(n, int(math.floor(duration * fps + 1e-9)) + 1)
    footage = Footage(
        "images", source, int(w), int(h), fps, n, f"{len(files)} image files", FootageCounts()
    )
    footage._frames = _image_frames(files[:n], footage, fps, timestamps)
    return footage


def _read_image(path: Path) -> np.ndarray:
    from wmrlab.experiments.cli.locate import read_image

    return read_image(path)


def _image_frames(files, footage: Footage, fps, timestamps) -> Iterator[FootageFrame]:
    counts = footage.counts
    for i, f in enumerate(files):
        try:
            image = _read_image(f)
        except OSError:
            counts.decode_errors += 1
            continue
        if image.dtype != np.uint8:
            image = (image // 257).astype(np.uint8) if image.dtype == np.uint16 else image
        if image.ndim == 3 and image.shape[2] == 4:
            image = image[:, :, :3]
        h, w = image.shape[:2]
        if (w, h) != (footage.width, footage.height):
            raise FootageError(
                f"image sequence {footage.name} has mixed sizes: {f.name} is {w}x{h}, the "
                f"first is {footage.width}x{footage.height}"
            )
        t = float(timestamps[i]) if timestamps is not None else i / fps
        out = FootageFrame(counts.decoded, t, np.ascontiguousarray(image))
        counts.decoded += 1
        yield out
    if counts.decoded == 0:
        raise FootageError(f"image sequence {footage.name}: no image decodes")


# ------------------------------------------------------------------------------------------
# Live cameras
# ------------------------------------------------------------------------------------------

#: Consecutive failed reads after which a live camera is taken as gone (the capture ends).
MAX_FAILED_READS = 30


def _open_camera(source: str, duration, size, capture) -> Footage:
    import cv2

    from wmrlab.experiments.cli.locate import quiet_stderr

    device = int(source) if source.strip().isdigit() else source
    if capture is None:
        capture = cv2.VideoCapture
    with quiet_stderr():  # OpenCV's backends print their own warnings for a missing device
        cap = capture(device)
        opened = bool(cap.isOpened())
        if opened and size is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(size[0]))
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(size[1]))
        ok, image = cap.read() if opened else (False, None)
    if not opened or not ok or image is None:
        cap.release()
        what = "does not open" if not opened else "opens but gives no frame"
        raise FootageError(
            f"camera {source} {what} (no such device, busy, or not a camera OpenCV can read)"
        )
    h, w = image.shape[:2]
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) or None
    footage = Footage("camera", str(source), int(w), int(h), fps, None, f"camera {source}")
    footage._frames = _camera_frames(cap, image, footage, duration)
    footage._close = cap.release
    return footage


def _camera_frames(cap, first, footage: Footage, duration) -> Iterator[FootageFrame]:
    import cv2

    counts = footage.counts
    clock0 = None
    last_t = -math.inf
    image, failed = first, 0
    while True:
        if image is not None:
            stamp = float(cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0) / 1000.0
            now = time.monotonic()
            if clock0 is None:
                # The driver's clock where it gives one (a V4L2 buffer timestamp), else ours.
                clock0 = ("driver", stamp) if stamp > 0 else ("monotonic", now)
            t = (stamp if clock0[0] == "driver" else now) - clock0[1]
            if duration is not None and t > duration:
                return
            if t > last_t:
                last_t = t
                out = FootageFrame(counts.decoded, t, image)
                counts.decoded += 1
                yield out
            else:
                counts.timestamp_errors += 1
        ok, image = cap.read()
        if not ok or image is None:
            counts.decode_errors += 1
            failed += 1
            image = None
            if failed >= MAX_FAILED_READS:
                return  # the camera is gone: the capture ends with what it has
        else:
            failed = 0
            h, w = image.shape[:2]
            if (w, h) != (footage.width, footage.height):
                raise FootageError(
                    f"camera {footage.name} changed its frame size to {w}x{h} from "
                    f"{footage.width}x{footage.height}"
                )


# ------------------------------------------------------------------------------------------
# After reading: gaps; reading ahead
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Gaps:
    """Intervals between frames longer than :data:`GAP_FACTOR` nominal periods.

    Attributes
    ----------
    period : float
        The nominal period, s: the median interval between frames (robust to drops and to a
        variable rate).
    gaps : int
        Intervals longer than ``GAP_FACTOR * period``.
    dropped : int
        Frames missing in them: ``round(interval / period) - 1`` each.
    longest : float
        Longest interval, s.
    """

    period: float
    gaps: int
    dropped: int
    longest: float


def count_gaps(times) -> Gaps:
    """The gaps and dropped frames in a sequence of frame times (s, increasing)."""
    t = np.asarray(times, dtype=np.float64)
    if len(t) < 2:
        return Gaps(math.nan, 0, 0, 0.0)
    d = np.diff(t)
    period = float(np.median(d))
    if not period > 0:
        return Gaps(period, 0, 0, float(d.max()))
    long = d[d > GAP_FACTOR * period]
    dropped = int(np.sum(np.maximum(np.round(long / period) - 1, 1))) if len(long) else 0
    return Gaps(period, int(len(long)), dropped, float(d.max()))


def read_ahead(frames: Iterator, depth: int = PREFETCH, should_stop=None) -> Iterator:
    """``frames`` read on a worker thread, up to ``depth`` ahead of the consumer (decoding
    releases the interpreter's lock, so it overlaps the vision step). Errors are raised in the
    consumer, in order; closing the returned generator stops the worker.

    Once ``should_stop()`` is true (a live capture's Ctrl-C) the worker reads no further, and
    the frames it had read are still handed over: everything captured up to it is kept. A
    source that delivers nothing more (a camera that hangs) ends the consumer's wait too.
    """
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def stopped() -> bool:
        return stop.is_set() or (should_stop is not None and should_stop())

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                q.put(entry, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work():
        try:
            while not stopped():
                try:
                    item = next(frames)
                except StopIteration:
                    break
                if not put((None, item)):
                    return
            put((None, done))
        except BaseException as exc:  # noqa: BLE001  (handed to the consumer)
            put((exc, None))

    worker = threading.Thread(target=work, name="wmrlab-footage", daemon=True)
    worker.start()
    try:
        while True:
            try:
                exc, item = q.get(timeout=0.2)
            except queue.Empty:
                if should_stop is not None and should_stop() and not worker.is_alive():
                    return
                if should_stop is not None and should_stop():
                    worker.join(timeout=1.0)  # it may be waiting for a frame that never comes
                    if worker.is_alive() and q.empty():
                        return
                continue
            if exc is not None:
                raise exc
            if item is done:
                return
            yield item
    finally:
        stop.set()
        with contextlib.suppress(queue.Empty):
            while True:
                q.get_nowait()
        worker.join(timeout=5.0)


def read_timestamps(path: Path) -> np.ndarray:
    """The ``t`` column of a CSV file (one row per frame, seconds, increasing), e.g. the
    ``camera_frames.csv`` of a run written with ``--camera-video``."""
    from wmrlab.experiments.files import read_csv_columns

    t = read_csv_columns(path, "--timestamps file", ("t",))["t"]
    if len(t) == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise FootageError(
            f"--timestamps file {path}: expected finite times in increasing order, one row a frame"
        )
    return t
