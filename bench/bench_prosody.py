"""Speed of prosody extraction f^p = [P, ΔP, I] (issue 3, "Speed"): real-time factor on one core.

Signals timed with :func:`analysis.features.prosody.extract_prosody` (default parameters:
two-pass automatic pitch range, 5 Hz low-pass):

* ``synthetic-60s``: a 60 s speech-like signal built here — a glottal pulse train whose F0
  follows slow declining phrases (90–220 Hz) with 0.3–0.8 s pauses, through three formant
  resonators, plus −60 dB noise;
* ``demo/<id>``: the demo corpus (:func:`analysis.demo.build_demo_corpus`, built into the
  data cache if missing; ``--demo-duration`` s per recording, default 60);
* ``real/<clip>``: ``../shared/data/styletalk-samples/wav/*.wav`` when present (16 kHz speech);
* ``real/styletalk-63s-16k`` and ``real/styletalk-63s-44k1-stereo``: the andrew_* clips (the
  lowest voice, the slowest to analyse: pitch floor ≈ 64 Hz, Praat's 47 ms windows need
  2048-point FFTs) concatenated and repeated to 63 s, written as 16 kHz mono and as 44.1 kHz
  stereo (the format of a mocap session's audio, read with a channel mix-down and
  ``resample_poly`` to 16 kHz inside the timed call), when the shared data are present;
* ``first call``: a fresh Python process (the machine's pinning inherited) timing
  ``import analysis.features.prosody`` plus the first ``extract_prosody`` of a real clip
  (imports, Praat start-up), median of 3 processes; the warm rows above exclude it.

Real-time factor = audio duration / extraction time, in wall-clock and in CPU time (the process
pinned to one CPU with ``os.sched_setaffinity``). The extraction is single-threaded, so CPU time
is its one-core cost; on a shared machine the wall clock also counts other processes' turns. Median of ``--repeats`` runs (≥ 5) after one
warm-up run. Audio files are read inside the timed call (reading is part of extraction).

Run ``.venv/bin/python bench/bench_prosody.py``; ``--write-readme`` puts the table in
``bench/README.md`` under ``## Prosody``; ``--smoke`` times a 5 s signal only, to check the script.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _report import write_readme_section  # noqa: E402
from scipy.signal import lfilter

from analysis.core import config
from analysis.corpus.io import read_wav, wav_info
from analysis.corpus.manifest import load_manifest
from analysis.demo import build_demo_corpus
from analysis.features.prosody import extract_prosody

README = Path(__file__).resolve().parent / "README.md"
SR = 16000
SEED = 20070415
TARGET_RTF = 100.0


def synthetic_speech(duration_s: float, rng: np.random.Generator, sr: int = SR) -> np.ndarray:
    """Phrases of 1–3 s (declining F0 with a syllable-rate wobble) separated by short pauses."""
    n = int(duration_s * sr)
    f0 = np.zeros(n)
    t = 0.0
    while t < duration_s:
        length = rng.uniform(1.0, 3.0)
        i0, i1 = int(t * sr), min(n, int((t + length) * sr))
        u = np.arange(i1 - i0) / sr
        start = rng.uniform(130, 220)
        f0[i0:i1] = np.maximum(90.0, start - 25 * u + 12 * np.sin(2 * np.pi * 4.5 * u))
        t += length + rng.uniform(0.3, 0.8)
    phase = np.cumsum(f0) / sr
    k = np.floor(phase)
    pulse = np.zeros(n)
    pulse[np.flatnonzero(np.diff(k, prepend=k[0]) > 0)] = 1.0
    y = lfilter([1.0], [1, -0.9], pulse)
    for fr, bw in [(650, 120), (1200, 90), (2500, 150)]:
        r = np.exp(-np.pi * bw / sr)
        y = lfilter([1 - r], [1, -2 * r * np.cos(2 * np.pi * fr / sr), r * r], y)
    y = 0.3 * y / np.max(np.abs(y))
    y[f0 == 0] = 0.0
    return y + 1e-3 * rng.standard_normal(n)


def time_one(audio, sr, repeats: int) -> tuple[float, float, dict]:
    """Median wall and CPU seconds of ``extract_prosody`` over ``repeats`` runs (after a warm-up)."""
    pf = extract_prosody(audio, sr, rng=np.random.default_rng(0))
    walls, cpus = [], []
    for i in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        extract_prosody(audio, sr, rng=np.random.default_rng(i))
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), pf.params


def signals(args) -> list[tuple[str, object, float | None, float]]:
    rng = np.random.default_rng(SEED)
    if args.smoke:
        return [("synthetic-5s", synthetic_speech(5.0, rng), SR, 5.0)]
    out: list[tuple[str, object, float | None, float]] = [
        ("synthetic-60s", synthetic_speech(60.0, rng), SR, 60.0)]
    if not args.no_demo:
        corpus = load_manifest(build_demo_corpus(seed=0, duration_s=args.demo_duration))
        for rec in corpus:
            out.append((f"demo/{rec.id}", rec.audio_path, None, rec.duration))
    shared = config.shared_data_dir()
    if shared is not None:
        wavs = sorted((shared / "styletalk-samples" / "wav").glob("*.wav"))
        for wav in wavs:
            out.append((f"real/{wav.stem}", wav, None, wav_info(wav).duration))
        long = long_real_recordings([w for w in wavs if w.stem.startswith("andrew")], args.tmp)
        out += [(name, path, None, 63.0) for name, path in long]
    return out


def long_real_recordings(wavs: list[Path], folder: Path) -> list[tuple[str, Path]]:
    """63 s of real speech as a 16 kHz mono and a 44.1 kHz stereo wav (see the module docstring)."""
    from scipy.io import wavfile
    from scipy.signal import resample_poly
    if not wavs:
        return []
    x = np.concatenate([read_wav(w)[0] for w in wavs])
    x = np.tile(x, int(np.ceil(63 * SR / x.size)))[:63 * SR]
    y = resample_poly(x, 441, 160)
    stereo = np.stack([y, 0.9 * y], axis=1)
    out = []
    for name, sr, data in (("real/styletalk-63s-16k", SR, x),
                           ("real/styletalk-63s-44k1-stereo", 44100, stereo)):
        path = folder / (name.split("/")[1] + ".wav")
        wavfile.write(path, sr, np.round(np.clip(data, -1, 1) * 32767).astype(np.int16))
        out.append((name, path))
    return out


def first_call(path: Path, runs: int = 3) -> tuple[float, float]:
    """Median (wall, CPU) seconds of import + first extraction in fresh processes."""
    import json
    import subprocess
    code = ("import time; w, c = time.perf_counter(), time.process_time(); "
            "from analysis.features.prosody import extract_prosody; "
            f"extract_prosody({str(path)!r}); import json; "
            "print(json.dumps([time.perf_counter() - w, time.process_time() - c]))")
    res = [json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                     text=True, check=True).stdout) for _ in range(runs)]
    return statistics.median(r[0] for r in res), statistics.median(r[1] for r in res)


def rows_by_name(rows, name: str) -> float:
    return next((r[1] for r in rows if r[0] == name), float("nan"))


def write_readme(section: str) -> None:
    write_readme_section("Prosody", section, README)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (median, ≥ 5)")
    parser.add_argument("--demo-duration", type=float, default=60.0,
                        help="seconds per demo recording")
    parser.add_argument("--no-demo", action="store_true", help="skip the demo corpus")
    parser.add_argument("--smoke", action="store_true", help="one 5 s signal, to check the script")
    parser.add_argument("--write-readme", action="store_true",
                        help="write the table to bench/README.md under ## Prosody")
    args = parser.parse_args(argv)
    if args.repeats < 5 and not args.smoke:
        parser.error("--repeats must be ≥ 5")
    pinned = "no"
    if hasattr(os, "sched_setaffinity"):
        cpu = sorted(os.sched_getaffinity(0))[-1]
        os.sched_setaffinity(0, {cpu})
        pinned = f"CPU {cpu}"

    import tempfile
    tmp = tempfile.TemporaryDirectory()
    args.tmp = Path(tmp.name)
    rows = []
    for name, audio, sr, dur in signals(args):
        wall, cpu_s, params = time_one(audio, sr, args.repeats)
        rows.append((name, dur, wall, cpu_s, dur / wall, dur / cpu_s,
                     params["pitch_floor"], params["pitch_ceiling"]))
        print(f"{name:28s} {dur:6.1f} s  wall {1e3 * wall:7.1f} ms  ×{dur / wall:6.1f} real time "
              f"(cpu ×{dur / cpu_s:6.1f})", flush=True)

    total_dur = sum(r[1] for r in rows)
    total_wall = sum(r[2] for r in rows)
    header = ("| signal | audio (s) | wall (ms) | CPU (ms) | × real time (wall) | "
              "× real time (CPU) | floor–ceiling (Hz) |\n|---|---|---|---|---|---|---|\n")
    body = "".join(f"| {n} | {d:.1f} | {1e3 * w:.1f} | {1e3 * c:.1f} | {rw:.0f} | {rc:.0f} | "
                   f"{fl:.0f}–{ce:.0f} |\n" for n, d, w, c, rw, rc, fl, ce in rows)
    total_cpu = sum(r[3] for r in rows)
    worst_wall = min(r[4] for r in rows)
    worst_cpu = min(r[5] for r in rows)
    summary = (f"\nAll signals: {total_dur:.1f} s of audio in {total_wall:.2f} s wall "
               f"(×{total_dur / total_wall:.0f} real time, slowest ×{worst_wall:.0f}) and "
               f"{total_cpu:.2f} s CPU (×{total_dur / total_cpu:.0f}, slowest ×{worst_cpu:.0f}). "
               f"Target ×{TARGET_RTF:.0f} on one core: "
               f"{'met' if worst_cpu >= TARGET_RTF else 'NOT met'} in CPU time, "
               f"{'met' if worst_wall >= TARGET_RTF else 'not met'} in wall time. "
               "The extraction is single-threaded, so CPU time is its one-core cost; wall time "
               "exceeds it only when other processes share the core (see the load average).\n")
    first = ""
    shared = config.shared_data_dir()
    clips = sorted((shared / "styletalk-samples" / "wav").glob("andrew*.wav")) if shared else []
    if clips and not args.smoke:
        fw, fc = first_call(clips[0])
        first = (f"\nFirst call (fresh process: import + first `extract_prosody` of "
                 f"{clips[0].name}, {rows_by_name(rows, 'real/' + clips[0].stem):.1f} s of audio; "
                 f"median of 3): {fw:.2f} s wall, {fc:.2f} s CPU.\n")
        print(first)
    tmp.cleanup()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    machine = (f"{platform.machine()}, {os.cpu_count()} CPUs visible, pinned: {pinned}, "
               f"1-min load average {load:.1f} at the end, Python {platform.python_version()}")
    table = header + body + summary + first
    print("\n" + table)
    print(machine)
    if args.write_readme and not args.smoke:
        section = (
            "## Prosody\n\n"
            "Command (one core really: BLAS threads off and the whole process pinned): "
            "`OPENBLAS_NUM_THREADS=1 taskset -c 1 .venv/bin/python bench/bench_prosody.py "
            f"--repeats {args.repeats} --write-readme`. On a shared, loaded machine (load average "
            "above the core count) read the CPU columns: the wall clock then mostly counts other "
            "processes' turns, and even CPU time varies by ±15 % between runs.\n\n"
            "`bench/bench_prosody.py` (issues 3 and 8): `extract_prosody` with default parameters "
            "(two-pass automatic pitch range = two Praat `To Pitch (ac)` passes, Kaiser intensity, "
            f"activity, 5 Hz low-pass), median of {args.repeats} runs after a warm-up, one core. "
            f"Machine: {machine}.\n\n" + table + "\n")
        write_readme(section)
        print(f"wrote {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
