"""Readers and writers for the corpus file formats: wav audio and pose csv.

Audio (§5 of the paper: 16 kHz, 16 bit) is always handed on as mono float64 in
[-1, 1] at :data:`TARGET_SR`; other rates and channel counts are accepted and
converted, and each conversion is reported in the returned ``notes``.

Pose csv holds one row per video frame::

    time,pitch,yaw,roll
    0.000000,1.250000,-0.500000,0.000000
    0.033333,1.260000,-0.480000,0.010000

``time`` in seconds, angles in degrees: pitch = rotation about x (nod),
yaw = about y (shake), roll = about z (tilt), relative to the speaker's neutral
head pose (the θ, φ, ψ of §2.1).
"""

from __future__ import annotations

import math
import os
import warnings
import wave
from fractions import Fraction
from pathlib import Path
from typing import NamedTuple

import numpy as np

from analysis.core.errors import AudioError, PoseError

#: Sample rate every loaded recording is converted to (Hz), as in the paper (§5).
TARGET_SR = 16000

#: Header of a pose csv, in this order.
POSE_HEADER = ("time", "pitch", "yaw", "roll")

#: Largest ``|time[0]|`` of a pose file used for analysis, in frame periods (see
#: :func:`check_pose_start`): within half a frame, frame k is nearest to k / fps anyway.
POSE_START_TOLERANCE_FRAMES = 0.5

#: Largest allowed relative deviation of one frame period from the median period.
#: 0.25 accepts jittery time stamps but rejects a dropped frame (a period of 2×).
POSE_RATE_TOLERANCE = 0.25


class WavInfo(NamedTuple):
    """What a wav header says, without decoding the samples."""

    n_frames: int        #: samples per channel
    sample_rate: int     #: Hz
    n_channels: int
    sample_format: str   #: e.g. ``"int16"``, ``"float32"``

    @property
    def duration(self) -> float:
        """Length in seconds, ``n_frames / sample_rate``."""
        return self.n_frames / self.sample_rate


_PCM_FORMATS = {1: "uint8", 2: "int16", 3: "int24", 4: "int32"}

#: Data-chunk size that streaming writers (e.g. ffmpeg to a pipe) put in a header of unknown length.
_UNKNOWN_SIZE = 0xFFFFFFFF


def _data_chunk(path: Path) -> tuple[int, int, int] | None:
    """(offset, declared size, block align) of a RIFF/WAVE file's ``data`` chunk, or None.

    Walks the chunk list of the header only (a few reads); None for anything that is not a
    plain little-endian RIFF/WAVE file with ``fmt `` before ``data``, which the decoders judge.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(12)
            if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
                return None
            pos, align = 12, None
            while True:
                f.seek(pos)
                ck = f.read(8)
                if len(ck) < 8:
                    return None
                size = int.from_bytes(ck[4:8], "little")
                if ck[:4] == b"fmt ":
                    fmt = f.read(min(size, 16))
                    align = int.from_bytes(fmt[12:14], "little") if len(fmt) >= 14 else None
                elif ck[:4] == b"data":
                    return (pos + 8, size, align) if align else None
                pos += 8 + size + (size & 1)  # chunks are padded to an even length
    except OSError:
        return None


def _check_complete(path: Path, info: WavInfo) -> None:
    """AudioError when the header declares more sample data than the file holds."""
    chunk = _data_chunk(path)
    if chunk is None:
        return
    offset, declared, align = chunk
    present = path.stat().st_size - offset
    if present >= declared:
        return
    have_s = present / align / info.sample_rate
    want_s = declared / align / info.sample_rate
    if declared == _UNKNOWN_SIZE:
        raise AudioError(
            f"audio file {path} has a streamed wav header (data size 0xFFFFFFFF, length unknown; "
            f"{have_s:.2f} s of samples present): its duration cannot be trusted; re-export it to "
            "a file, e.g. `ffmpeg -i in.wav -ar 16000 -ac 1 out.wav`")
    raise AudioError(
        f"audio file {path} is truncated: its header declares {declared} bytes of samples "
        f"({want_s:.2f} s) but only {present} bytes ({have_s:.2f} s) are present; the "
        "copy or export was cut short: copy or export the recording again")


def wav_info(path: str | os.PathLike) -> WavInfo:
    """Read a wav file's header only (cheap even for long recordings).

    Parameters
    ----------
    path : str or Path
        A RIFF/WAVE file: integer PCM (8, 16, 24, 32 bit) or IEEE float.

    Returns
    -------
    WavInfo

    Raises
    ------
    AudioError
        If the file is missing, not a wav file, has a nonsensical header, or is truncated (its
        header declares more sample bytes than the file holds: a cut-short copy, which decoders
        would otherwise read as a shorter recording with only a warning).
    """
    path = Path(path)
    if not path.is_file():
        raise AudioError(f"audio file {path} does not exist; check the path (relative paths "
                         "resolve against the manifest's folder)")
    try:
        with wave.open(str(path), "rb") as w:
            info = WavInfo(w.getnframes(), w.getframerate(), w.getnchannels(),
                           _PCM_FORMATS.get(w.getsampwidth(), f"pcm{8 * w.getsampwidth()}"))
    except (wave.Error, EOFError) as exc:
        # The stdlib reads integer PCM only; IEEE float (format 3) goes through scipy,
        # memory-mapped so that nothing is decoded.
        info = _scipy_info(path, exc)
    except OSError as exc:
        raise AudioError(f"cannot read audio file {path}: {exc}; check its permissions") from exc
    if info.sample_rate <= 0 or info.n_channels <= 0:
        raise AudioError(f"audio file {path} has a broken header (rate {info.sample_rate} Hz, "
                         f"{info.n_channels} channels); re-export it as 16 kHz 16-bit PCM wav")
    _check_complete(path, info)
    return info


def _scipy_info(path: Path, first_error: Exception) -> WavInfo:
    from scipy.io import wavfile

    try:
        with warnings.catch_warnings():
            # a truncated file only warns here; _check_complete then refuses it
            warnings.simplefilter("ignore", wavfile.WavFileWarning)
            try:
                sr, data = wavfile.read(str(path), mmap=True)
            except ValueError as exc:
                if "mmap" not in str(exc):
                    raise
                # e.g. 24-bit WAVE_FORMAT_EXTENSIBLE: scipy cannot memory-map it, so decode.
                sr, data = wavfile.read(str(path))
    except Exception as exc:  # scipy raises ValueError, or worse, on garbage
        raise AudioError(
            f"audio file {path} is not a readable wav file ({first_error}; {exc}); "
            "convert it to 16 kHz 16-bit PCM wav, e.g. `ffmpeg -i in -ar 16000 -ac 1 out.wav`"
        ) from exc
    n_channels = 1 if data.ndim == 1 else data.shape[1]
    info = WavInfo(int(data.shape[0]), int(sr), int(n_channels), str(data.dtype))
    del data
    return info


def mixdown_note(path: str | os.PathLike, n_channels: int) -> str:
    """The note recorded when a multi-channel wav is mixed down."""
    return f"{Path(path).name}: mixed down {n_channels} channels to mono (channel mean)"


def resample_note(path: str | os.PathLike, sr: int, target_sr: int) -> str:
    """The note recorded when a wav is resampled."""
    return (f"{Path(path).name}: resampled {sr} Hz -> {target_sr} Hz "
            "(scipy.signal.resample_poly)")


def read_wav(path: str | os.PathLike, target_sr: int = TARGET_SR
             ) -> tuple[np.ndarray, int, list[str]]:
    """Decode a wav file to mono float64 at ``target_sr``.

    Parameters
    ----------
    path : str or Path
        Integer PCM (8-bit unsigned, 16, 24 or 32-bit signed) or 32/64-bit float wav.
    target_sr : int, default 16000
        Output rate in Hz.

    Returns
    -------
    samples : ndarray, shape (n_samples,), float64
        Full scale is ±1: integers are divided by 2^(bits-1) (8-bit: offset 128
        removed first). Values outside [-1, 1] (float wavs, or resampling
        overshoot) are clipped, and a note says how many.
    sr : int
        Always ``target_sr``.
    notes : list of str
        One sentence per conversion made: mix-down (channel mean), resampling
        (``scipy.signal.resample_poly`` with its default Kaiser window), clipping.

    Raises
    ------
    AudioError
        Missing, unreadable or empty file, or non-finite samples.
    """
    path = Path(path)
    if int(target_sr) != target_sr or target_sr <= 0:
        raise AudioError(f"target_sr={target_sr!r} must be a positive integer rate in Hz")
    target_sr = int(target_sr)
    info = wav_info(path)
    if info.n_frames == 0:
        raise AudioError(f"audio file {path} is empty (0 samples); replace it with the recording")
    decoded = _read_pcm_stdlib(path, info)
    if decoded is not None:
        sr, data = decoded
    else:
        sr, data = _read_scipy(path)
    data = np.asarray(data)
    notes: list[str] = []
    if data.ndim == 2:
        ch = data.shape[1]
        if ch > 1:
            notes.append(mixdown_note(path, ch))
        # channel mean, one column at a time: the same sums as x.mean(axis=1) in the same order,
        # ~5x faster than reducing along the short, strided axis of an (n, ch) array
        x = _to_float(data[:, 0], path)
        for j in range(1, ch):
            x = x + _to_float(data[:, j], path)
        x = x / ch if ch > 1 else x
    else:
        x = _to_float(data, path)
    if x.size == 0:
        raise AudioError(f"audio file {path} is empty (0 samples); replace it with the recording")
    if not np.all(np.isfinite(x)):
        raise AudioError(f"audio file {path} contains NaN or infinite samples; re-export it")
    if sr != target_sr:
        from scipy.signal import resample_poly  # only when needed: a ~0.7 s import

        ratio = Fraction(target_sr, int(sr))
        x = resample_poly(x, ratio.numerator, ratio.denominator)
        notes.append(resample_note(path, int(sr), target_sr))
    n_clip = int(np.count_nonzero(np.abs(x) > 1.0))
    if n_clip:
        x = np.clip(x, -1.0, 1.0)
        notes.append(f"{path.name}: clipped {n_clip} samples outside [-1, 1]")
    return np.ascontiguousarray(x, dtype=np.float64), target_sr, notes


def _read_pcm_stdlib(path: Path, info: WavInfo) -> tuple[int, np.ndarray] | None:
    """Integer PCM through the stdlib :mod:`wave` (no ``scipy.io`` import, ~0.2 s of CPU on a
    first call), as scipy would return it: uint8, int16, int32, and 24-bit left-justified in
    int32. None for what :mod:`wave` cannot read (IEEE float, WAVE_FORMAT_EXTENSIBLE)."""
    try:
        with wave.open(str(path), "rb") as w:
            width, ch, sr = w.getsampwidth(), w.getnchannels(), w.getframerate()
            raw = w.readframes(w.getnframes())
    except (wave.Error, EOFError):
        return None
    except OSError as exc:
        raise AudioError(f"cannot read audio file {path}: {exc}; check its permissions") from exc
    n = len(raw) // (width * ch)
    if n != info.n_frames:
        raise AudioError(f"audio file {path} is truncated: {n} of the {info.n_frames} samples "
                         "its header declares are present; copy or export the recording again")
    if width == 3:
        b = np.frombuffer(raw, dtype=np.uint8, count=n * ch * 3).reshape(-1, 3).astype(np.int32)
        data = (b[:, 0] << 8) | (b[:, 1] << 16) | (b[:, 2] << 24)
    elif width in (1, 2, 4):
        data = np.frombuffer(raw, dtype={1: np.uint8, 2: "<i2", 4: "<i4"}[width])
    else:
        return None
    return sr, (data.reshape(-1, ch) if ch > 1 else data)


def _read_scipy(path: Path) -> tuple[int, np.ndarray]:
    from scipy.io import wavfile

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", wavfile.WavFileWarning)
            sr, data = wavfile.read(str(path))
    except Exception as exc:
        raise AudioError(f"cannot decode audio file {path}: {exc}; re-export it as 16 kHz "
                         "16-bit PCM wav") from exc
    for w in caught:
        # scipy only warns ("Reached EOF prematurely") on a truncated file: refuse it instead
        if "EOF" in str(w.message):
            raise AudioError(f"audio file {path} is truncated ({w.message}); copy or export the "
                             "recording again")
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return int(sr), data


def _to_float(data: np.ndarray, path: Path) -> np.ndarray:
    if data.dtype == np.uint8:
        return (data.astype(np.float64) - 128.0) / 128.0
    if np.issubdtype(data.dtype, np.signedinteger):
        # scipy returns 24-bit PCM left-justified in int32, so int32 full scale holds.
        return data.astype(np.float64) / float(2 ** (8 * data.dtype.itemsize - 1))
    if np.issubdtype(data.dtype, np.floating):
        return data.astype(np.float64)
    raise AudioError(f"audio file {path} has unsupported sample type {data.dtype}; "
                     "re-export it as 16-bit PCM wav")


def read_pose_csv(path: str | os.PathLike, rate_tolerance: float = POSE_RATE_TOLERANCE
                  ) -> tuple[np.ndarray, float, np.ndarray]:
    """Read a pose csv (header ``time,pitch,yaw,roll``; seconds, degrees).

    Parameters
    ----------
    path : str or Path
    rate_tolerance : float, default 0.25
        Every frame period ``time[k+1] - time[k]`` must lie within this relative
        deviation of the median period: the frame rate must be constant.

    Returns
    -------
    angles : ndarray, shape (n_frames, 3), float64, degrees
        Columns [pitch, yaw, roll] = rotations about x, y, z.
    fps : float
        ``(n_frames - 1) / (time[-1] - time[0])``, snapped to the nearest multiple
        of 0.001 when the difference is within what 1 µs rounding of the two end
        time stamps explains (so files written at 30 fps give exactly 30.0).
    times : ndarray, shape (n_frames,), float64, seconds
        The ``time`` column as written (this reader accepts any start; analysis requires 0,
        see :func:`check_pose_start`).

    Raises
    ------
    PoseError
        Missing file, wrong header, a row that is not 4 numbers, NaN/inf values,
        fewer than 2 frames, time not strictly increasing, or a non-constant rate.
    """
    path = Path(path)
    if not path.is_file():
        raise PoseError(f"pose file {path} does not exist; check the path (relative paths "
                        "resolve against the manifest's folder)")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise PoseError(f"cannot read pose file {path}: {exc}; it must be a UTF-8 text csv "
                        "with header time,pitch,yaw,roll") from exc
    lines = text.splitlines()
    if not lines:
        raise PoseError(f"pose file {path} is empty; it needs the header time,pitch,yaw,roll "
                        "and one row per video frame")
    header = tuple(h.strip() for h in lines[0].split(","))
    if header != POSE_HEADER:
        raise PoseError(f"pose file {path} has header {lines[0].strip()!r}; expected exactly "
                        f"{','.join(POSE_HEADER)!r} (seconds, then degrees about x, y, z)")
    rows: list[list[float]] = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(",")
        try:
            if len(fields) != 4:
                raise ValueError(f"{len(fields)} fields")
            rows.append([float(f) for f in fields])
        except ValueError as exc:
            raise PoseError(f"pose file {path}, line {lineno}: {line.strip()!r} is not 4 "
                            f"comma-separated numbers ({exc}); fix or remove that row") from None
    if len(rows) < 2:
        raise PoseError(f"pose file {path} has {len(rows)} frame(s); at least 2 are needed to "
                        "read the frame rate")
    table = np.asarray(rows, dtype=np.float64)
    bad = ~np.isfinite(table)
    if bad.any():
        k = int(np.argmax(bad.any(axis=1)))
        col = POSE_HEADER[int(np.argmax(bad[k]))]
        raise PoseError(f"pose file {path}, frame {k} (line {k + 2}): {col} is NaN or infinite; "
                        "interpolate the gap (or cut the recording) before use")
    times, angles = table[:, 0].copy(), np.ascontiguousarray(table[:, 1:])
    dt = np.diff(times)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise PoseError(f"pose file {path}, frame {k} (line {k + 2}): time {times[k]:.6f} s "
                        f"does not increase (previous {times[k - 1]:.6f} s); time must be "
                        "strictly increasing, one row per frame in order")
    median = float(np.median(dt))
    dev = np.abs(dt - median) / median
    if np.any(dev > rate_tolerance):
        k = int(np.argmax(dev > rate_tolerance))
        raise PoseError(
            f"pose file {path}, frames {k}-{k + 1} (lines {k + 2}-{k + 3}): frame period "
            f"{dt[k]:.6f} s differs from the median {median:.6f} s by more than "
            f"{100 * rate_tolerance:.0f}%; the frame rate must be constant (fill dropped "
            "frames by interpolation)")
    span = float(times[-1] - times[0])
    fps = (len(times) - 1) / span
    snapped = round(fps, 3)
    if abs(fps - snapped) <= fps * 1.5e-6 / span:
        fps = snapped
    return angles, float(fps), times


def write_pose_csv(path: str | os.PathLike, angles: np.ndarray, fps: float, *,
                   overwrite: bool = False) -> Path:
    """Write head angles as a pose csv, ``time = k / fps``.

    Parameters
    ----------
    path : str or Path
        Destination; missing parent folders are created.
    angles : array_like, shape (n_frames, 3), degrees
        Columns [pitch, yaw, roll] (about x, y, z); ``n_frames >= 2``, finite.
    fps : float
        Frame rate in Hz, > 0.
    overwrite : bool, default False
        An existing file is never replaced unless this is True.

    Returns
    -------
    Path
        The written file.

    Notes
    -----
    Values are written with 6 decimals: 1 µs for time, 1e-6 degrees for angles.

    Raises
    ------
    PoseError
        Bad shape, non-finite values, bad ``fps``, or an existing file without
        ``overwrite=True``.
    """
    path = Path(path)
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 2:
        raise PoseError(f"write_pose_csv({path}): angles must have shape (n_frames >= 2, 3) "
                        f"[pitch, yaw, roll] in degrees, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise PoseError(f"write_pose_csv({path}): angles contain NaN or inf; interpolate first")
    if not (isinstance(fps, (int, float, np.number)) and math.isfinite(fps) and fps > 0):
        raise PoseError(f"write_pose_csv({path}): fps={fps!r} must be a positive number (Hz)")
    t = np.arange(a.shape[0], dtype=np.float64) / float(fps)
    body = "".join(f"{tk:.6f},{p:.6f},{y:.6f},{r:.6f}\n" for tk, (p, y, r) in zip(t, a))
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with open(path, "w" if overwrite else "x", encoding="utf-8", newline="\n") as f:
            f.write(",".join(POSE_HEADER) + "\n" + body)
    except FileExistsError:
        raise PoseError(f"pose file {path} already exists; pass overwrite=True to replace it "
                        "or choose another path") from None
    return path


def check_pose_start(times: np.ndarray, fps: float, path: str | os.PathLike) -> None:
    """Refuse a pose whose ``time`` column does not start at 0 (within half a frame).

    Every consumer of a recording (prosody extraction from the wav file, the label streams,
    synthesis, evaluation) puts pose frame k at ``k / fps`` on the audio's clock, which starts
    at 0. A pose file starting at ``t0 = time[0]`` is therefore refused rather than silently
    shifted by ``t0`` against the speech; the message names the offset and the fix. (Aligning
    it instead would mean trimming the audio in every consumer; one explicit fix of the data is
    safer.) ``|t0| ≤`` :data:`POSE_START_TOLERANCE_FRAMES` frame periods is accepted: frame k is
    then still the frame nearest to ``k / fps``, e.g. trackers that stamp frame centres at
    ``(k + ½) / fps``.

    Raises
    ------
    PoseError
        ``|time[0]|`` more than half a frame period.
    """
    t0 = float(times[0])
    if abs(t0) <= POSE_START_TOLERANCE_FRAMES / float(fps) + 1.5e-6:  # + csv's 1 µs rounding
        return
    if t0 > 0:
        fix = (f"cut the first {t0:.6f} s from the audio (e.g. `ffmpeg -ss {t0:.6f} -i in.wav "
               f"out.wav`) and subtract {t0:.6f} from the time column, so both start together")
    else:
        fix = (f"drop the pose rows before time 0 (or cut the first {-t0:.6f} s of the video's "
               "pose) and shift the time column to start at 0")
    raise PoseError(
        f"pose file {path} starts at time {t0:.6f} s, not 0 (an offset of {t0 * fps:.1f} frames "
        f"at {fps:g} fps): pose frame k is aligned to the audio at k / fps, so this offset would "
        f"shift every gesture against the speech by {t0:.3f} s; {fix}")
