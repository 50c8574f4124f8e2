"""``face-studio speak``: clips with sound, the FAP track, long texts, bad input (issue 7)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from studio.cli import main
from studio.formats.fap_file import read_fap
from studio.formats.face_files import write_face_files
from studio.formats.face_files import read_face

from test_speech import needs_espeak

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [needs_espeak, pytest.mark.render]


def run(capsys, *args):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def face_file(studio, tmp_path_factory):
    face = studio.random_faces(1, seed=4, sigma=2.0)[0]
    folder = tmp_path_factory.mktemp("speaker")
    write_face_files(face, folder, ("fdp",))
    return folder / f"{face.name}.fdp.json"


def _decode(path, *args) -> bytes:
    import imageio_ffmpeg

    return subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-i", str(path), *args, "-"],
                          capture_output=True, check=True).stdout


def _streams(path, size):
    """Decoded video frame count and audio sample count (22050 Hz mono) of an MP4."""
    video = _decode(path, "-map", "0:v", "-f", "rawvideo", "-pix_fmt", "gray")
    assert len(video) % (size * size) == 0
    audio = _decode(path, "-map", "0:a", "-f", "s16le", "-ac", "1", "-ar", "22050")
    return len(video) // (size * size), len(audio) // 2


@pytest.mark.slow
def test_speak_writes_a_clip_with_sound_and_its_track(capsys, tmp_path, face_file):
    outs = [tmp_path / "c.mp4", tmp_path / "c.fap", tmp_path / "c.wav"]
    code, out, err = run(capsys, "speak", face_file, "Hello there, my friend. Papa bought a map.",
                         *[a for o in outs for a in ("--out", o)], "--size", "96", "--expression", "joy:30")
    assert code == 0, err
    assert all(o.is_file() for o in outs) and "phonemes" in out
    frames, samples = _streams(tmp_path / "c.mp4", 96)
    # the streams last as long as each other within one frame
    assert abs(frames / 30.0 - samples / 22050.0) <= 1.0 / 30.0 + 1e-6
    track = read_fap(tmp_path / "c.fap")
    assert len(track) == frames and (track.expressions[:, :2] == (1, 30)).all()
    assert track.values[:, 3].max() > 100  # the jaw opens for the vowels


@pytest.mark.parametrize("args, message", [
    (["", "--out", "c.mp4"], "text is empty"), (["hi", "--out", "c.avi"], "use .mp4"),
    (["hi", "--out", "c.mp4", "--voice", "xx-nowhere"], "unknown voice"),
    (["hi", "--out", "c.mp4", "--expression", "smirk:20"], "unknown expression"),
    (["hi", "--out", "c.mp4", "--expression", "joy:99"], "0..63"),
    (["hi", "--out", "c.mp4", "--rate", "5"], "words per minute"),
    (["hi", "--out", "c.mp4", "--fps", "0"], "fps must be"),
    (["hi", "--out", "c.mp4", "--out", "c.mp4"], "twice")])
def test_speak_bad_input_writes_nothing(capsys, tmp_path, face_file, args, message):
    code, _, err = run(capsys, "speak", face_file, *[tmp_path / a if a.startswith("c.") else a for a in args])
    assert code == 2 and message in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


def test_speak_text_that_is_not_utf8(capsys, tmp_path, face_file):
    bad = tmp_path / "t.txt"
    bad.write_bytes(b"caf\xe9 au lait")
    code, _, err = run(capsys, "speak", face_file, "--text-file", bad, "--out", tmp_path / "c.fap")
    assert code == 2 and "not valid UTF-8" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]


def test_speak_lists_voices(capsys, face_file):
    code, out, _ = run(capsys, "speak", face_file, "--out", "x.mp4", "--list-voices")
    assert code == 0 and "gmw/en-US" in out and len(out.splitlines()) > 50
    # the list needs no face and no output
    code, alone, _ = run(capsys, "speak", "--list-voices")
    assert code == 0 and alone == out


@pytest.mark.parametrize("words, missing", [((), "face, --out"), (("f.fdp.json", "hi"), "--out")])
def test_speak_without_face_or_out_is_a_usage_error(capsys, tmp_path, words, missing):
    code, _, err = run(capsys, "speak", *words)
    assert code == 2 and err.strip() == f"face-studio speak: error: the following arguments are required: {missing}"


def test_a_reader_that_leaves_is_not_an_error():
    """``face-studio speak --list-voices | head -1``: the command stops quietly with
    SIGPIPE's status, as Unix tools do (here the reader is gone before the list is written)."""
    proc = subprocess.Popen([sys.executable, "-m", "studio.cli", "speak", "--list-voices"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141 and err == b""


@pytest.mark.slow
def test_bilabials_close_the_lips_and_vowels_open_the_jaw(studio, face_file):
    """At each p/b/m centre, and in the clip's frame nearest it, the inner lips
    meet; at open vowels the jaw opens."""
    from studio.animation.faps import FapFrame, load_visemes
    from studio.speech.coarticulation import mouth_track, segments
    from studio.speech.phonemes import load_phoneme_table
    from studio.speech.tts import synthesize

    face = read_face(face_file, studio.context)
    an, fdps = face.animator, studio.feature_points
    table = load_phoneme_table()
    s = synthesize("Papa bought a map. Bob may be mobile. Father parks the car.", "en-us")
    segs = segments(s.phonemes, s.sample_rate, table)
    visemes = load_visemes()
    up, low = fdps.index("2.2"), fdps.index("2.3")
    ref = FapFrame.neutral()
    ref.values = visemes[10]
    full_jaw = an.faps.state(ref).jaw_open
    checked = {1: 0, 10: 0}
    times = np.arange(int(np.ceil(s.duration * 30))) / 30  # a 30 fps clip's frames
    clip = mouth_track(segs, times, table, visemes)
    for g in segs:
        if g.viseme not in checked:
            continue
        # at the centre, and in the frame nearest it: what the clip shows
        for values in (mouth_track(segs, np.array([g.centre]), table, visemes)[0],
                       clip[min(int(round(g.centre * 30)), len(times) - 1)]):
            frame = FapFrame.neutral()
            frame.values = values
            state = an.faps.state(frame)
            p = fdps.positions(an.rig.deform(state))
            if g.viseme == 1:
                assert p[up, 1] - p[low, 1] < 1.0
            else:
                assert state.jaw_open >= 0.6 * full_jaw
        checked[g.viseme] += 1
    assert checked[1] >= 8 and checked[10] >= 3


@pytest.mark.slow
def test_ten_thousand_characters_stream_to_an_mp4(studio, tmp_path, face_file, monkeypatch):
    """A 10,000-character text (about 11 minutes of speech) becomes an MP4 frame
    by frame: the rig state of a frame is solved only just before it is encoded,
    every frame passes through the progress bar, and the streams keep time."""
    import studio.formats.video as video
    from studio.animation.faps import FapAnimator
    from studio.jobs.speak import write_speech

    sentence = "The quick brown fox jumps over the lazy dog, and papa bought a map of the moon. "
    text = (sentence * (10_000 // len(sentence) + 1))[:10_000]
    solved, encoded, lead = [0], [0], [0]
    state = FapAnimator.state

    def counting_state(self, *args, **kwargs):
        solved[0] += 1
        return state(self, *args, **kwargs)

    write_mp4 = video.write_mp4

    def counting_mp4(path, frames, *args, **kwargs):
        def watched():
            for frame in frames:
                lead[0] = max(lead[0], solved[0] - encoded[0])
                encoded[0] += 1
                yield frame
        return write_mp4(path, watched(), *args, **kwargs)

    monkeypatch.setattr(FapAnimator, "state", counting_state)
    monkeypatch.setattr(video, "write_mp4", counting_mp4)
    bars = []

    class Bar:
        def __init__(self, total):
            self.total, self.done, self.closed = total, 0, False
            bars.append(self)

        def update(self, n):
            self.done += n

        def close(self):
            self.closed = True

    out = tmp_path / "long.mp4"
    clip = write_speech(studio, face_file, text, [out], fps=2, size=64, progress=Bar)
    assert clip.duration > 8 * 60 and clip.frames == encoded[0] > 900
    # streamed: a handful of frames in flight (the GL thread's look-ahead), never the clip
    assert 1 <= lead[0] <= 4
    assert len(bars) == 1 and bars[0].total == bars[0].done == clip.frames and bars[0].closed
    frames, samples = _streams(out, 64)
    assert frames == clip.frames
    assert abs(frames / 2.0 - samples / 22050.0) <= 0.5 + 1e-6
