"""Speech closures (issue 18): the lips shut over the audible closure of p, b,
m (the silence before a stop's release, a nasal's murmur), rest before the
first sound, and the lower lip against the upper incisors on f, v."""

from __future__ import annotations

import ctypes.util

import numpy as np
import pytest

from studio.base.errors import DataFileError

HAVE_ESPEAK = ctypes.util.find_library("espeak-ng") is not None
needs_espeak = pytest.mark.skipif(not HAVE_ESPEAK, reason="libespeak-ng1 is not installed")
FPS = 30.0


def _silences(speech, symbols="pb"):
    """(start, end) s of the digital-silence-ish stretch (5 ms windows below 2 %
    of the loudest) ending at each p/b segment: measured here, independently
    of the studio's own detection."""
    a = speech.audio.astype(np.float64)
    win = int(0.005 * speech.sample_rate)
    rms = np.sqrt((a[:len(a) // win * win].reshape(-1, win) ** 2).mean(axis=1))
    quiet = rms < 0.02 * rms.max()
    out = []
    for p in speech.phonemes:
        if p.symbol[0] in symbols:
            j = p.start // win
            while j > 0 and quiet[j - 1]:
                j -= 1
            out.append((j * win / speech.sample_rate, p.start / speech.sample_rate))
    return out


def _track(speech, audio=True):
    from studio.animation.faps import load_visemes
    from studio.speech.track import SpeechStyle, speech_track

    return speech_track(speech.phonemes, speech.sample_rate, speech.duration, FPS, load_visemes(),
                        SpeechStyle(blinks=False, head_motion=False), audio=speech.audio if audio else None)


@needs_espeak
def test_closure_holds_over_the_silence_before_each_p():
    from studio.animation.faps import load_visemes
    from studio.speech.tts import synthesize

    s = synthesize("Peter Piper picked a peck of pickled peppers.", "en-us")
    spans = _silences(s)
    # espeak-ng's p: 35-70 ms of silence, then its segment (the release)
    assert len(spans) == 8 and all(0.03 <= b - a <= 0.08 for a, b in spans)
    track, viseme = _track(s), load_visemes()[1]
    times = np.arange(len(track)) / FPS
    inside = [k for a, b in spans for k in np.flatnonzero((times >= a) & (times <= b))]
    assert len(inside) >= 10
    for k in inside:  # every frame in a silence shows the closed lips in full
        np.testing.assert_allclose(track.values[k, :69], viseme, atol=1e-9)


@needs_espeak
def test_frame_zero_is_at_rest_before_the_first_sound():
    from studio.speech.tts import synthesize

    s = synthesize("Happy maps.", "en-us")  # starts with a transparent h and an open vowel
    track = _track(s)
    assert np.abs(track.values[0, 3:19]).max() < 1e-9  # jaw and lips at rest (blinks, head off)
    assert track.values[3, 3] > 100  # ...and the jaw is open a few frames later


@needs_espeak
def test_without_the_audio_a_p_closes_a_fixed_lead_before_its_segment():
    from studio.speech.coarticulation import CLOSURE_LEAD_S, closures, segments
    from studio.speech.phonemes import load_phoneme_table
    from studio.speech.tts import synthesize

    table = load_phoneme_table()
    s = synthesize("a puppy, a baby", "en-us")
    segs = segments(s.phonemes, s.sample_rate, table)
    by_centre = {round(h.centre, 6): h for h in closures(segs, table) if h.viseme}
    for g in segs:
        if g.symbol.startswith("p"):
            h = by_centre[round(g.centre, 6)]
            assert h.start <= g.start - 0.5 * CLOSURE_LEAD_S and h.end == pytest.approx(g.centre)
    with_audio = closures(segs, table, s.audio, s.sample_rate)
    for h in with_audio[1:]:
        assert h.start <= h.end and h.ramp_in > 0 and h.ramp_out > 0


def test_closure_lists_are_checked():
    from studio.speech.phonemes import parse_phoneme_table

    each = {str(k): 1.0 for k in range(15)}
    good = {"pause": ["_"], "transparent": ["h"], "ignore_pattern": "^$", "prefix": {"p": 1},
            "jaw_faps": [3], "closing": [1], "dominance": {"lips": each, "jaw": each}}
    assert parse_phoneme_table(dict(good, closing_to_end=["m"])).closing_to_end == ("m",)
    for bad in ("m", [1], [""]):
        with pytest.raises(DataFileError, match="closing_to_end"):
            parse_phoneme_table(dict(good, closing_to_end=bad))


@pytest.mark.slow
@needs_espeak
def test_on_the_mesh_lips_shut_in_the_silences_and_touch_the_teeth_on_f_v(studio):
    """A random face: the inner lips' gap inside every pre-burst silence, and
    the lower lip to the upper incisors' edge on f and v."""
    from scipy.spatial import cKDTree

    from studio.animation.contacts import labiodental_vertices
    from studio.speech.tts import synthesize

    face = studio.random_faces(1, seed=11, sigma=1.5)[0]
    an, f = face.animator, studio.feature_points
    rig, rest = an.rig, an.rig.rest
    sel = f.selector[[f.index(i) for i in ("2.2", "2.3", "8.2", "9.10")]]
    at = sel @ rest
    edge, lower = labiodental_vertices(rig)
    s = synthesize("Bob may keep five puppies.", "en-us")
    track = _track(s)
    verts = [rig.deform(st) for st in an.states(track)]
    points = np.array([sel @ v for v in verts])  # (T, 4, 3)
    gap = points[:, 0, 1] - points[:, 1, 1]
    times = np.arange(len(track)) / FPS
    inside = [k for a, b in _silences(s) for k in np.flatnonzero((times >= a) & (times <= b))]
    assert inside and gap[inside].max() <= 1.0
    assert gap[0] <= at[0, 1] - at[1, 1] + 1e-6  # frame 0: no more open than the neutral face
    from studio.animation.faps import load_visemes

    labiodental = load_visemes()[2]
    held = np.abs(track.values[:, :69] - labiodental).max(axis=1) < 1e-9
    fv = []
    for p in s.phonemes:
        if p.symbol[0] in "fv":  # each f/v holds the contact on a frame at least (its tail may be a p's closure)
            frames = np.flatnonzero((times >= p.start / s.sample_rate) & (times <= p.end / s.sample_rate) & held)
            assert len(frames), p
            fv += list(frames)
    assert fv
    contact = [cKDTree(verts[k][lower]).query(verts[k][edge])[0].min() for k in fv]
    assert max(contact) <= 1.5
    # the upper lip is lifted off the incisors (its inner contour above where it rests)
    lifted = [points[k, 0, 1] - at[0, 1] for k in fv]
    assert min(lifted) > 2.0, lifted
