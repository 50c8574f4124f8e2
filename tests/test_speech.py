"""Speech (issue 7, in progress): espeak-ng synthesis with phoneme timing,
phonemes to visemes, coarticulation."""

from __future__ import annotations

import ctypes.util
import os

import numpy as np
import pytest

from studio.base.errors import DataFileError, StudioError
from studio.speech.phonemes import IGNORED, PAUSE, TRANSPARENT, load_phoneme_table, parse_phoneme_table

HAVE_ESPEAK = ctypes.util.find_library("espeak-ng") is not None
if not HAVE_ESPEAK and os.environ.get("FACE_STUDIO_REQUIRE_SPEECH") == "1":
    raise RuntimeError("espeak-ng is required: apt install libespeak-ng1 espeak-ng-data")
needs_espeak = pytest.mark.skipif(not HAVE_ESPEAK, reason="libespeak-ng1 is not installed")

CORPUS = {
    "en-us": "The quick brown fox jumps over the lazy dog. Judge the measure of vision, church, thin, then, sing.",
    "en-gb": "Hot pot, water, bath, nurse, square, near, tour.",
    "de": "Zwölf Boxkämpfer jagen Viktor quer über den großen Sylter Deich. Ich, ach, Bücher.",
    "fr": "Portez ce vieux whisky au juge blond qui fume. Un bon vin blanc.",
    "es": "El veloz murciélago hindú comía feliz cardillo y kiwi.",
    "it": "Quel vituperabile xenofobo zelante assaggia il whisky ed esclama: alleluja!",
    "pt": "Luís argüia à Júlia que brações, fé, chá, óxido, pôr, zângão eram palavras do português.",
    "pl": "Pchnąć w tę łódź jeża lub ośm skrzyń fig.",
    "ru": "Съешь же ещё этих мягких французских булок, да выпей чаю.",
    "ja": "いろはにほへと ちりぬるを",
    "cmn": "我能吞下玻璃而不伤身体。",
}


@needs_espeak
def test_synthesis_gives_audio_and_ordered_phonemes():
    from studio.speech.tts import synthesize

    s = synthesize("Hello world. Papa bought a map.", "en-us")
    assert s.sample_rate == 22050 and s.audio.dtype == np.int16 and 1.0 < s.duration < 4.0
    starts = np.array([p.start for p in s.phonemes])
    ends = np.array([p.end for p in s.phonemes])
    assert (np.diff(starts) > 0).all() and (ends > starts).all() and ends[-1] == len(s.audio)
    symbols = [p.symbol for p in s.phonemes]
    assert symbols[:4] == ["h", "@", "l", "oU"] and symbols.count("p") == 3
    # the audio is silent in pauses and loud in vowels
    rms = lambda p: float(np.sqrt(np.mean(s.audio[p.start:p.end].astype(float) ** 2)))  # noqa: E731
    vowel = next(p for p in s.phonemes if p.symbol == "oU")
    pause = next(p for p in s.phonemes if p.symbol == "_")
    assert rms(vowel) > 10 * rms(pause)


@needs_espeak
def test_rate_changes_the_duration():
    from studio.speech.tts import synthesize

    slow = synthesize("Speaking slowly and then quickly.", "en-us", 120)
    fast = synthesize("Speaking slowly and then quickly.", "en-us", 300)
    assert slow.duration > 1.8 * fast.duration


@needs_espeak
def test_every_phoneme_of_many_languages_has_a_rule():
    from studio.speech.tts import synthesize

    table = load_phoneme_table()
    unknown = {}
    for voice, text in CORPUS.items():
        for p in synthesize(text, voice).phonemes:
            if not table.known(p.symbol):
                unknown.setdefault(voice, set()).add(p.symbol)
    assert not unknown


@needs_espeak
@pytest.mark.parametrize("call, message", [
    (("",), "empty"), (("   \n",), "empty"), ((b"caf\xe9",), "not valid UTF-8"),
    (("hello", "xx-nowhere"), "unknown voice 'xx-nowhere'"), (("hello", "en-us", 5), "words per minute"),
    (("hello", "en-us", float("nan")), "words per minute"), (("hello", "en-us", "fast"), "words per minute")])
def test_bad_speech_requests(call, message):
    from studio.speech.tts import synthesize

    with pytest.raises(StudioError, match=message):
        synthesize(*call)


def test_phoneme_rules():
    t = load_phoneme_table()
    cases = {"p": 1, "b": 1, "m": 1, "f": 2, "T": 3, "d": 4, "k": 5, "tS": 6, "dZ": 6, "S": 6, "s": 7, "z": 7,
             "n": 8, "l": 8, "r": 9, "A:": 10, "E": 11, "I": 12, "Q": 13, "U": 14, "u:": 14, "ts": 7,
             "_": PAUSE, "_:": PAUSE, "h": TRANSPARENT, "(en)": IGNORED, "???": TRANSPARENT}
    assert {s: t.viseme(s) for s in cases} == cases
    assert not t.known("???") and t.known("tS;")
    assert t.glide("aI") == (10, 12) and t.glide("aI3") == (10, 12) and t.glide("a") is None


def test_phoneme_table_is_checked():
    each = {str(k): 1.0 for k in range(15)}
    good = {"pause": ["_"], "transparent": ["h"], "ignore_pattern": "^\\(", "prefix": {"p": 1},
            "jaw_faps": [3], "closing": [1], "dominance": {"lips": each, "jaw": each}}
    assert parse_phoneme_table(good).viseme("p") == 1
    for change, message in [({"prefix": {"p": 15}}, "visemes are 1..14"),
                            ({"dominance": {"lips": each, "jaw": {"0": 1.0}}}, "jaw must give a positive value"),
                            ({"dominance": {"lips": each}}, "dominance.jaw is missing"),
                            ({"jaw_faps": [99]}, "jaw_faps"), ({"closing": [0]}, "closing"),
                            ({"diphthong": {"aI": [10]}}, "two visemes"),
                            ({"ignore_pattern": "("}, "ignore_pattern"), ({"prefix": None}, "prefix")]:
        doc = dict(good, **change)
        if change.get("prefix", 0) is None:
            del doc["prefix"]
        with pytest.raises(DataFileError, match=message):
            parse_phoneme_table(doc)


@needs_espeak
def test_coarticulation_blends_and_peaks_at_the_centres():
    from studio.animation.faps import load_visemes
    from studio.speech.coarticulation import mouth_track, segments, viseme_weights
    from studio.speech.tts import synthesize

    t = load_phoneme_table()
    s = synthesize("Papa bought a map. Bob may be mobile.", "en-us")
    segs = segments(s.phonemes, s.sample_rate, t)
    fps = 30.0
    times = np.arange(int(s.duration * fps) + 1) / fps
    w = viseme_weights(segs, times, t)
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    # blended, not stepped: most frames mix several segments
    assert (w.max(axis=0) < 0.9).mean() > 0.3
    for k, g in enumerate(segs):
        if g.viseme == 1:  # p b m reach their full shape at their centre: the lips close
            visemes = load_visemes()
            np.testing.assert_allclose(mouth_track(segs, np.array([g.centre]), t, visemes)[0], visemes[1],
                                       atol=1e-9)
        if g.viseme:
            assert abs(times[np.argmax(w[k])] - g.centre) <= 1.0 / fps + 1e-9


@needs_espeak
def test_coarticulation_in_blocks_equals_all_at_once(monkeypatch):
    """Blocks of frames with only the segments near them give the whole-text answer."""
    import studio.speech.coarticulation as co
    from studio.animation.faps import load_visemes
    from studio.speech.tts import synthesize

    table, visemes = load_phoneme_table(), load_visemes()
    s = synthesize("Papa bought a map of the moon. " * 12, "en-us")
    segs = co.segments(s.phonemes, s.sample_rate, table)
    times = np.arange(int(np.ceil(s.duration * 30))) / 30
    monkeypatch.setattr(co, "COARTICULATION_BLOCK_FRAMES", 64)
    blocked = co.mouth_track(segs, times, table, visemes)
    monkeypatch.setattr(co, "COARTICULATION_BLOCK_FRAMES", 10**9)
    monkeypatch.setattr(co, "COARTICULATION_REACH_SCALES", np.inf)
    whole = co.mouth_track(segs, times, table, visemes)
    assert len(times) > 4 * 64 and len(segs) > 100
    np.testing.assert_allclose(blocked, whole, atol=1e-9 * np.abs(whole).max())
