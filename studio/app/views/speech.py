"""Speech page: the current face says a text (espeak-ng), as a video with
sound, with its FAP track to download."""

from __future__ import annotations

import tempfile
from pathlib import Path

import streamlit as st

from ...animation.faps import EXPRESSIONS
from .. import state

SAMPLE = "Hello! I am a face from the studio. Papa bought me a map of the moon."
SIZES = {"preview (256 px)": 256, "full (512 px)": 512}
#: Longest clip the app makes, s: about 45 s of rendering at 512² on two
#: cores, which every other session of the server shares (the CLI makes up
#: to an hour).
APP_MAX_SECONDS = 60.0


@st.cache_resource(show_spinner=False)
def _voices() -> list[tuple[str, str]]:
    from ...speech.tts import voices

    return sorted(((v.languages or (v.identifier,))[0], v.name) for v in voices())


class _Bar:
    """The clip job's progress, on a Streamlit progress bar."""

    def __init__(self, total: int):
        self.total, self.done, self.shown = max(total, 1), 0, -1
        self.bar = st.progress(0.0, text="Rendering frames…")

    def update(self, n: int) -> None:
        self.done += n
        percent = min(100 * self.done // self.total, 100)
        if percent != self.shown:  # a message to the browser per percent, not per frame
            self.shown = percent
            self.bar.progress(percent / 100, text=f"Rendering frames… {self.done}/{self.total}")

    def close(self) -> None:
        self.bar.empty()


CLIPS = "sp_clips"  #: this session's clips, newest last (a few MB each)
KEEP = 4


def _clip(face, fingerprint: str, text: str, voice: str, rate: int, expression: str | None, size: int
          ) -> tuple[bytes, bytes, str]:
    """The clip of a request, made once per session (with a progress bar)."""
    from ...jobs.speak import write_speech

    clips = st.session_state.setdefault(CLIPS, {})
    key = (fingerprint, text, voice, rate, expression, size)
    if key in clips:
        return clips[key]
    with tempfile.TemporaryDirectory() as tmp:
        mp4, fap = Path(tmp) / "speech.mp4", Path(tmp) / "speech.fap"
        clip = write_speech(state.studio(), face, text, [mp4, fap], voice, rate, expression, 30.0, size,
                            progress=_Bar, max_seconds=APP_MAX_SECONDS)
        summary = f"{clip.duration:.1f} s of speech, {clip.phonemes} phonemes, {clip.frames} frames"
        clips[key] = (mp4.read_bytes(), fap.read_bytes(), summary)
    while len(clips) > KEEP:
        clips.pop(next(iter(clips)))
    return clips[key]


def page() -> None:
    st.title("Speech")
    st.caption("The current face says a text: espeak-ng's voice and phoneme timing, the visemes blended by "
               "coarticulation, blinks and slight head motion, all through the face's muscles.")
    face = state.current_face()
    if face is None:
        st.info("No face yet: make one on the Random, Identikit or Photo page, or load an FDP file on Export.")
        return
    st.markdown(f"**{face.name}** — {state.describe(face)}")
    text = st.text_area("Text", SAMPLE, key="sp_text", max_chars=2000, height=100)
    voices = _voices()
    codes = [code for code, _ in voices]
    left, mid, right = st.columns(3)
    voice = left.selectbox("Voice", codes, index=codes.index("en-us") if "en-us" in codes else 0, key="sp_voice",
                           format_func=lambda c: f"{c} — {dict(voices)[c]}")
    rate = mid.slider("Rate (words per minute)", 80, 300, 175, 5, key="sp_rate")
    size = right.radio("Size", list(SIZES), key="sp_size", horizontal=True)
    e1, e2 = st.columns(2)
    held = e1.selectbox("Expression while speaking", ("none",) + EXPRESSIONS, key="sp_expr")
    level = e2.slider("Its intensity (MPEG-4, 0..63)", 0, 63, 25, key="sp_level", disabled=held == "none")
    expression = None if held == "none" else f"{held}:{level}"
    if st.button("Speak", type="primary", key="sp_go"):
        st.session_state["sp_request"] = (text, voice, rate, expression, SIZES[size])
    request = st.session_state.get("sp_request")
    if request is None:
        return
    video, fap, summary = _clip(face, state.fingerprint(face), *request)
    player, _ = st.columns([3, 2])  # at about its own size, not blown up to the page's width
    player.video(video, format="video/mp4")
    player.caption(summary)
    a, b, _ = st.columns([1, 1, 2])
    a.download_button("Video (MP4, H.264 + AAC)", video, f"{face.name}_speech.mp4", "video/mp4", key="sp_dl_mp4")
    b.download_button("FAP track (.fap)", fap, f"{face.name}_speech.fap", "text/plain", key="sp_dl_fap")
