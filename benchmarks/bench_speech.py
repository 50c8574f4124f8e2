"""Speech clips: sync, articulation and speed (issue 7).

    .venv/bin/python benchmarks/bench_speech.py [--articulation]

- sync: every viseme's peak weight against its segment's centre (a phoneme,
  or a diphthong's half; frames at 30 fps), and the MP4's video and audio
  stream lengths;
- articulation: the inner lips' gap at each p/b/m centre, the jaw at each
  open vowel (/A:/, /a/, ...) against viseme 10 alone, and over a 30-second
  paragraph the Pearson correlation of the mouth's opening with the audio's
  energy (RMS over each frame's 1/30 s, centred on the frame);
- closures (issue 18), on the animated mesh of a clip's 30 fps frames: the
  inner lips' gap (2.2 - 2.3) at every frame inside the audible closure of a
  p/b (the silence ending at its segment: 5 ms windows below 2 % of the
  clip's loudest) or an m (its segment, the nasal murmur), at frame 0
  (before any sound), and for f/v the distance from the lower lip to the
  upper incisors' edge at every frame inside their segments;
- speed: 10 s of speech at 30 fps rendered and encoded to MP4 at 512² and at
  256² (the preview), from the FDP file to the closed file (a fresh face: its
  rig is built each time), and the part after the rig is built; the same
  256² clip by ``face-studio speak`` in a fresh process;
- long texts: 10,000 characters to a 256² MP4 (every frame through the
  progress bar, the peak resident memory before and after) and to a .fap
  track. Takes about 10 minutes in all.
"""

from __future__ import annotations

import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from report import print_table

PARAGRAPH = ("The studio makes faces from the statistics of real people. Each face is described by eighty four "
             "feature points, and a generic head is bent to fit them. Muscles pull on the skin, the jaw turns, the "
             "eyes blink, and the lips shape every sound. Give it a line of text, and it speaks with its own "
             "voice, in time with the sound. Caricatures, expressions and whole crowds of people come from the "
             "same model. It runs on an ordinary computer, without a graphics card, and everything it makes can "
             "be taken into other tools.")
CLOSURE_TEXTS = ("Peter Piper picked a peck of pickled peppers.", "Bob may move five vivid vans.",
                 "Happy maps, a puppy, ample fees.", "Papa bought a map of the moon, and we will go there by boat.")
TEN_SECONDS = ("Good morning. My name is Face Studio, and I was made from the statistics of real faces. "
               "Papa bought a map of the moon, and we will go there by boat. I hope you will come too.")


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _frames_and_samples(path: Path, size: int) -> tuple[int, int]:
    import imageio_ffmpeg

    def decode(*args):
        return subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-i", str(path), *args, "-"],
                              capture_output=True, check=True).stdout

    video = decode("-map", "0:v", "-f", "rawvideo", "-pix_fmt", "gray")
    audio = decode("-map", "0:a", "-f", "s16le", "-ac", "1", "-ar", "22050")
    return len(video) // (size * size), len(audio) // 2


def closure_rows(an, fdps, visemes) -> list[tuple]:
    """The closure and labiodental lines, measured on the mesh of each frame."""
    from scipy.spatial import cKDTree

    from studio.animation.contacts import labiodental_vertices
    from studio.speech.track import SpeechStyle, speech_track
    from studio.speech.tts import synthesize

    rig, fps = an.rig, 30.0
    sel = fdps.selector[[fdps.index(i) for i in ("2.2", "2.3", "8.2", "9.10")]]
    at = sel @ rig.rest
    edge, lower = labiodental_vertices(rig)  # the upper incisors' edge, the lower lip near the midline
    gaps, firsts, contacts = {"p b": [], "m": []}, [], []
    for text in CLOSURE_TEXTS:
        s = synthesize(text, "en-us")
        a = s.audio.astype(np.float64)
        win = int(0.005 * s.sample_rate)
        rms = np.sqrt((a[:len(a) // win * win].reshape(-1, win) ** 2).mean(axis=1))
        quiet = rms < 0.02 * rms.max()
        track = speech_track(s.phonemes, s.sample_rate, s.duration, fps, visemes,
                             SpeechStyle(blinks=False, head_motion=False), audio=s.audio)
        times = np.arange(len(track)) / fps
        verts = [rig.deform(st) for st in an.states(track)]
        gap = np.array([float(np.diff((sel[:2] @ v)[::-1, 1])[0]) for v in verts])
        firsts.append(gap[0])
        for p in s.phonemes:
            lo, hi = p.start / s.sample_rate, p.end / s.sample_rate
            if p.symbol[0] in "pb":
                j = p.start // win
                while j > 0 and quiet[j - 1]:
                    j -= 1
                lo, hi = j * win / s.sample_rate, lo  # the silence ending at the segment
            inside = np.flatnonzero((times >= lo) & (times <= hi))
            if p.symbol[0] in "pbm":
                gaps["m" if p.symbol[0] == "m" else "p b"] += list(gap[inside])
            elif p.symbol[0] in "fv":
                contacts += [float(cKDTree(v[lower]).query(v[edge])[0].min()) for v in (verts[k] for k in inside)]
    rows = []
    for kind, g in gaps.items():
        label = "pre-burst silences of p/b" if kind == "p b" else "nasal murmurs of m"
        rows.append((f"lip gap inside the {label}, {len(g)} frames (max)", f"{max(g):.2f} mm", "<= 1 mm",
                     f"{max(g):.2f}"))
    neutral = float(at[0, 1] - at[1, 1])
    rows.append((f"lip gap at frame 0, before any sound, {len(firsts)} clips (max)", f"{max(firsts):.2f} mm",
                 f"<= neutral {neutral:.2f} mm", f"{max(firsts) / neutral:.2f}"))
    rows.append((f"f/v: lower lip to upper incisor edge, {len(contacts)} frames (max; median)",
                 f"{max(contacts):.2f}; {np.median(contacts):.2f} mm", "<= 1.5 mm", f"{max(contacts) / 1.5:.2f}"))
    return rows


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--articulation", action="store_true",
                    help="the sync, articulation and closure lines alone (a minute, not ten)")
    args = ap.parse_args()
    from studio.animation.faps import FapFrame, load_visemes
    from studio.jobs.speak import write_speech
    from studio.speech.coarticulation import closures, mouth_track, segments, viseme_weights
    from studio.speech.phonemes import load_phoneme_table
    from studio.speech.track import SpeechStyle, speech_track
    from studio.speech.tts import synthesize
    from studio.studio import Studio

    print(f"Face Studio speech benchmark - {platform.node()}, Python {platform.python_version()}")
    studio = Studio()
    folder = Path(tempfile.mkdtemp())
    face = studio.random_faces(1, seed=4, sigma=2.0)[0]
    from studio.formats.face_files import write_face_files

    write_face_files(face, folder, ("fdp",))
    face_file = folder / f"{face.name}.fdp.json"
    an, fdps, table, visemes = face.animator, studio.feature_points, load_phoneme_table(), load_visemes()
    fps = 30.0
    rows = []

    # sync and articulation over the paragraph
    s = synthesize(PARAGRAPH, "en-us")
    segs = segments(s.phonemes, s.sample_rate, table)
    times = np.arange(int(np.ceil(s.duration * fps))) / fps
    w = viseme_weights(segs, times, table)
    offsets = [abs(times[np.argmax(w[k])] - g.centre) * fps for k, g in enumerate(segs) if g.viseme]
    rows.append((f"viseme peak - segment centre, {len(offsets)} segments (max; median)",
                 f"{max(offsets):.2f}; {np.median(offsets):.2f} fr", "<= 1 frame", f"{max(offsets):.2f}"))
    sel = fdps.selector[[fdps.index("2.2"), fdps.index("2.3")]]
    ref = FapFrame.neutral()
    ref.values = visemes[10]
    full_jaw = an.faps.state(ref).jaw_open
    # at each p/b/m and open vowel's centre, and at the 30 fps frame nearest it (what a clip shows)
    holds = closures(segs, table, s.audio, s.sample_rate)  # as a clip has them, from the audio
    clip_mouth = mouth_track(segs, times, table, visemes, holds)
    found = {"centre": ([], []), "frame": ([], [])}
    for g in segs:
        if g.viseme in (1, 10):
            for where, values in (("centre", mouth_track(segs, np.array([g.centre]), table, visemes, holds)[0]),
                                  ("frame", clip_mouth[min(int(round(g.centre * fps)), len(times) - 1)])):
                frame = FapFrame.neutral()
                frame.values = values
                st = an.faps.state(frame)
                gaps, jaws = found[where]
                if g.viseme == 1:
                    p = sel @ an.rig.deform(st)
                    gaps.append(p[0, 1] - p[1, 1])
                else:
                    jaws.append(st.jaw_open / full_jaw)
    for where, label in (("centre", "centres"), ("frame", "nearest frames")):
        gaps, jaws = found[where]
        rows.append((f"lip gap at p/b/m {label}, {len(gaps)} (max)", f"{max(gaps):.2f} mm", "< 1 mm",
                     f"{max(gaps):.2f}"))
        rows.append((f"jaw at open vowels' {label} / viseme 10 alone, {len(jaws)} (min)", f"{min(jaws):.2f}",
                     ">= 0.60", f"{min(jaws) / 0.6:.2f}"))
    track = speech_track(s.phonemes, s.sample_rate, s.duration, fps, visemes, SpeechStyle(blinks=False,
                                                                                          head_motion=False),
                         audio=s.audio)
    opening = np.array([float(np.diff((sel @ an.rig.deform(st))[::-1, 1])[0]) for st in an.states(track)])
    a = s.audio.astype(np.float64)
    hop = s.sample_rate / fps
    energy = np.array([np.sqrt(np.mean(a[max(int((k - 0.5) * hop), 0):max(int((k + 0.5) * hop), 1)] ** 2))
                       for k in range(len(track))])
    r = float(np.corrcoef(opening, energy)[0, 1])
    rows.append((f"mouth opening ~ audio energy over {s.duration:.0f} s (Pearson r)", f"{r:.3f}", ">= 0.5",
                 f"{r / 0.5:.2f}"))
    rows += closure_rows(an, fdps, visemes)
    if args.articulation:
        print_table(rows)
        return

    # speed: 10 s of speech to MP4, from the FDP file (a fresh face each time)
    ten = synthesize(TEN_SECONDS, "en-us")
    for size, target in ((512, 15.0), (256, 5.0)):
        out = folder / f"s{size}.mp4"
        started = {}

        def bar(total, started=started):
            started["frames"] = time.perf_counter()  # the rig is built, the first frame is next
            return _NoBar()

        t = time.perf_counter()
        clip = write_speech(studio, face_file, TEN_SECONDS, [out], size=size, progress=bar)
        took = time.perf_counter() - t
        frames, samples = _frames_and_samples(out, size)
        scaled = took * 10.0 / clip.duration
        drawing = (t + took - started["frames"]) * 10.0 / clip.duration
        rows.append((f"{size}²: {clip.duration:.1f} s of speech, FDP file to MP4 (per 10 s)", f"{scaled:.1f} s",
                     f"<= {target:g} s", f"{scaled / target:.2f}"))
        rows.append((f"{size}²: of which the frames rendered and encoded", f"{drawing:.1f} s", "-", "-"))
        rows.append((f"{size}²: video vs audio stream length", f"{abs(frames / fps - samples / 22050) * fps:.2f} fr",
                     "<= 1 frame", "-"))
    del ten
    # the same from the command line in a fresh process (Python, the studio's data, the GL context)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "studio.cli", "speak", str(face_file), TEN_SECONDS, "--size", "256",
                    "--out", str(folder / "cli.mp4")], check=True, capture_output=True)
    rows.append(("256²: `face-studio speak` in a fresh process, wall", f"{time.perf_counter() - t:.1f} s", "-", "-"))

    # 10,000 characters to a 256² MP4: streamed, with a progress bar
    long_text = (PARAGRAPH + " ") * (10_000 // (len(PARAGRAPH) + 1) + 1)
    long_text = long_text[:10_000]
    counted = []

    class _Counting(_NoBar):
        def update(self, n):
            counted.append(n)

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t = time.perf_counter()
    clip = write_speech(studio, face_file, long_text, [folder / "long.mp4"], size=256,
                        progress=lambda total: _Counting())
    took = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows.append((f"10,000 characters ({clip.duration / 60:.1f} min) to a 256² MP4", f"{took:.0f} s", "-", "-"))
    rows.append(("  frames through the progress bar / in the clip", f"{sum(counted)} / {clip.frames}", "all", "-"))
    rows.append(("  peak resident memory before / after it", f"{before:.0f} / {peak:.0f} MB", "-", "-"))

    # 10,000 characters to a .fap track
    t = time.perf_counter()
    clip = write_speech(studio, face_file, long_text, [folder / "long.fap"])
    took = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows.append((f"10,000 characters ({clip.duration / 60:.1f} min of speech) to .fap", f"{took:.1f} s", "-", "-"))
    rows.append(("peak resident memory of the whole benchmark", f"{peak:.0f} MB", "-", "-"))
    print_table(rows)


if __name__ == "__main__":
    main()
