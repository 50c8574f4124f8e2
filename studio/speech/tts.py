"""Text to speech with exact phoneme timing: espeak-ng through ctypes.

espeak-ng (GPL-3.0-or-later; the Debian packages ``libespeak-ng1`` and
``espeak-ng-data``) is loaded at run time as a shared library: the studio
neither ships nor links it. It is run in synchronous mode with phoneme events
(../shared/FACTS.md): a callback receives the 16-bit mono PCM and, per
phoneme, its mnemonic and the index of its first sample, which is exact
(``audio_position`` is whole milliseconds, rounded down, and is not used).

espeak-ng keeps global state and cannot be initialised twice in one process
(``espeak_Terminate`` then ``espeak_Initialize`` hangs), so one engine is
made per process and every call holds its lock.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..base.constants import SPEECH_MAX_CHARS
from ..base.errors import StudioError

log = logging.getLogger(__name__)

#: Speaking rates espeak-ng accepts (words per minute; its default is 175).
SPEECH_MIN_RATE_WPM = 80
SPEECH_MAX_RATE_WPM = 450

LIBRARY = "libespeak-ng.so.1"
# espeak_AUDIO_OUTPUT, espeakINITIALIZE_*, espeak_EVENT_TYPE, espeak_POSITION_TYPE,
# espeakCHARS_UTF8 and espeak_PARAMETER values of speak_lib.h
_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INIT_PHONEME_EVENTS, _INIT_DONT_EXIT = 0x0001, 0x8000
_EVENT_LIST_TERMINATED, _EVENT_END, _EVENT_PHONEME = 0, 5, 7
_POS_CHARACTER, _CHARS_UTF8 = 1, 1
_RATE = 1
_EE_OK = 0


class _Event(ctypes.Structure):
    # espeak_EVENT on x86-64: 40 bytes, the id union (char[8]) at offset 32
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", ctypes.c_char * 8)]


class _Voice(ctypes.Structure):
    _fields_ = [("name", ctypes.c_char_p), ("languages", ctypes.c_char_p), ("identifier", ctypes.c_char_p),
                ("gender", ctypes.c_ubyte), ("age", ctypes.c_ubyte), ("variant", ctypes.c_ubyte),
                ("xx1", ctypes.c_ubyte), ("score", ctypes.c_int), ("spare", ctypes.c_void_p)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


@dataclass(frozen=True)
class Phoneme:
    """One phoneme of synthesised speech."""

    symbol: str  #: espeak-ng's mnemonic, stress marks removed ("h", "oU", "_:" a pause)
    start: int  #: first sample
    end: int  #: first sample of the next phoneme (or the end of the audio)


@dataclass(frozen=True)
class Speech:
    """Synthesised audio and its phonemes.

    Attributes
    ----------
    audio : (N,) int16
        Mono PCM.
    sample_rate : int
        Samples per second (22050 for espeak-ng).
    phonemes : tuple of Phoneme
        In order, covering the audio from the first phoneme on.
    """

    audio: np.ndarray
    sample_rate: int
    phonemes: tuple[Phoneme, ...]

    @property
    def duration(self) -> float:
        """Length of the audio (s)."""
        return len(self.audio) / self.sample_rate


@dataclass(frozen=True)
class Voice:
    identifier: str  #: what ``voice=`` takes (e.g. "gmw/en-US")
    name: str  #: e.g. "English_(America)"
    languages: tuple[str, ...]  #: its language code (e.g. "en-us")


class _Engine:
    """The process's espeak-ng (use :func:`engine`)."""

    def __init__(self):
        path = ctypes.util.find_library("espeak-ng") or LIBRARY
        try:
            self.lib = ctypes.CDLL(path)
        except OSError:
            raise StudioError("speech needs espeak-ng: install the Debian packages libespeak-ng1 and "
                              "espeak-ng-data (bash scripts/quickstart.sh does)") from None
        lib = self.lib
        lib.espeak_Initialize.restype = ctypes.c_int
        lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
        lib.espeak_Synth.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                                     ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
        lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        lib.espeak_ListVoices.restype = ctypes.POINTER(ctypes.POINTER(_Voice))
        lib.espeak_ListVoices.argtypes = [ctypes.c_void_p]
        self.sample_rate = lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None,
                                                 _INIT_PHONEME_EVENTS | _INIT_DONT_EXIT)
        if self.sample_rate <= 0:
            raise StudioError("espeak-ng did not start (its data folder espeak-ng-data is missing?)")
        self.lock = threading.Lock()
        self._pcm: list[np.ndarray] = []
        self._events: list[tuple[int, int, bytes]] = []
        self._callback = _CALLBACK(self._receive)  # kept alive as long as the engine
        lib.espeak_SetSynthCallback(self._callback)
        self.voices = self._list_voices()

    def _receive(self, wav, n, events) -> int:
        if n > 0:
            self._pcm.append(np.ctypeslib.as_array(wav, (n,)).copy())
        k = 0
        while events[k].type != _EVENT_LIST_TERMINATED:
            e = events[k]
            if e.type in (_EVENT_PHONEME, _EVENT_END):
                self._events.append((e.type, e.sample, e.id if e.type == _EVENT_PHONEME else b""))
            k += 1
        return 0

    def _list_voices(self) -> tuple[Voice, ...]:
        out, array = [], self.lib.espeak_ListVoices(None)
        k = 0
        while array[k]:
            v = array[k].contents
            # languages: (priority byte, NUL-terminated code) pairs; only the first,
            # the voice's own language, is reliably terminated in espeak-ng 1.51
            raw = ctypes.string_at(v.languages)
            first = raw[1:].decode("ascii", "replace")
            out.append(Voice(v.identifier.decode(), v.name.decode(), (first,) if first else ()))
            k += 1
        return tuple(out)

    def synthesize(self, text: str, voice: str, rate_wpm: int) -> tuple[np.ndarray, list[tuple[int, int, bytes]]]:
        data = text.encode("utf-8") + b"\0"
        with self.lock:
            if self.lib.espeak_SetVoiceByName(voice.encode("ascii")) != _EE_OK:
                raise StudioError(f"espeak-ng could not load voice {voice!r}")
            self.lib.espeak_SetParameter(_RATE, int(rate_wpm), 0)
            self._pcm, self._events = [], []
            buf = ctypes.create_string_buffer(data)
            code = self.lib.espeak_Synth(buf, len(data), 0, _POS_CHARACTER, 0, _CHARS_UTF8, None, None)
            self.lib.espeak_Synchronize()
            if code != _EE_OK:
                raise StudioError(f"espeak-ng failed to synthesise the text (error {code})")
            pcm = np.concatenate(self._pcm) if self._pcm else np.zeros(0, np.int16)
            return pcm.astype(np.int16, copy=False), list(self._events)


@lru_cache(maxsize=1)
def engine() -> _Engine:
    """The process's espeak-ng engine (started on first use)."""
    return _Engine()


def voices() -> tuple[Voice, ...]:
    """The voices espeak-ng offers."""
    return engine().voices


def find_voice(name: str) -> str:
    """The espeak-ng identifier of a voice given by language code ("en-us",
    "de"), identifier ("gmw/en-US", "en") or name, case-blind; a StudioError
    naming a few otherwise."""
    key = str(name).strip().lower()
    table = voices()
    for match in (lambda v: key == v.identifier.lower() or key in (x.lower() for x in v.languages),
                  lambda v: key == v.identifier.lower().rsplit("/", 1)[-1],
                  lambda v: key == v.name.lower()):
        for v in table:
            if match(v):
                return v.identifier
    some = ", ".join(sorted({v.languages[0] for v in table if v.languages})[:12])
    raise StudioError(f"unknown voice {name!r}; espeak-ng has {len(table)} voices, e.g. {some} "
                      f"(face-studio speak --list-voices lists them)")


def check_rate(rate) -> int:
    """A speaking rate in words per minute within espeak-ng's range."""
    try:
        value = float(rate)
    except (TypeError, ValueError):
        raise StudioError(f"rate must be a number of words per minute, not {rate!r}") from None
    if not np.isfinite(value) or not SPEECH_MIN_RATE_WPM <= value <= SPEECH_MAX_RATE_WPM:
        raise StudioError(f"rate must be {SPEECH_MIN_RATE_WPM} to {SPEECH_MAX_RATE_WPM} words per minute, "
                          f"not {rate!r}")
    return int(round(value))


def check_text(text) -> str:
    """Text to speak: a non-empty string (bytes must be UTF-8)."""
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise StudioError(f"the text is not valid UTF-8 (byte {exc.start}: {bytes(text)[exc.start]:#04x})") \
                from None
    if not isinstance(text, str):
        raise StudioError("the text must be a string")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        # a command line's undecodable bytes arrive as surrogates U+DC80..U+DCFF
        code = ord(text[exc.start])
        what = f"byte {code - 0xDC00:#04x}" if 0xDC80 <= code <= 0xDCFF else f"lone surrogate U+{code:04X}"
        raise StudioError(f"the text is not valid UTF-8 ({what} at character {exc.start})") from None
    text = text.replace("\0", " ")
    if not text.strip():
        raise StudioError("the text is empty: give something to say")
    if len(text) > SPEECH_MAX_CHARS:
        raise StudioError(f"the text has {len(text):,} characters; at most {SPEECH_MAX_CHARS:,} "
                          f"(about {SPEECH_MAX_CHARS // 1000} minutes of speech) in one clip")
    return text


def synthesize(text, voice: str = "en-us", rate_wpm: int = 175) -> Speech:
    """Speak a text: the audio and its phonemes with their sample positions.

    Parameters
    ----------
    text : str or bytes (UTF-8)
    voice : str
        A language code or voice identifier of espeak-ng (:func:`voices`).
    rate_wpm : int
        Speaking rate, words per minute (espeak-ng's default is 175).
    """
    text = check_text(text)
    ident = find_voice(voice)
    rate = check_rate(rate_wpm)
    eng = engine()
    pcm, events = eng.synthesize(text, ident, rate)
    starts = [(s, i.decode("ascii", "replace").replace("'", "").replace(",", "")) for t, s, i in events
              if t == _EVENT_PHONEME]
    phonemes = []
    for k, (s, sym) in enumerate(starts):
        end = starts[k + 1][0] if k + 1 < len(starts) else len(pcm)
        if end > s and sym:
            phonemes.append(Phoneme(sym, int(s), int(min(end, len(pcm)))))
    return Speech(audio=pcm, sample_rate=eng.sample_rate, phonemes=tuple(phonemes))
