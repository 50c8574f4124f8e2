"""Units, standard sizes and the few constants several packages share.

Lengths are millimetres unless a name says otherwise. Axes follow the ICT
model: +x is the subject's left, +y up, +z out of the face.

A tuned parameter of one algorithm lives in that algorithm's module, with the
reason for its value; only what more than one package reads is kept here.
"""

from __future__ import annotations

# --- units ---------------------------------------------------------------
#: The ICT archive is in centimetres; the studio works in millimetres.
MM_PER_CM = 10.0

# --- MPEG-4 (ISO/IEC 14496-2) ---------------------------------------------
#: Feature-point groups 2-11 and their sizes: 84 points in all.
FDP_GROUP_SIZES = {2: 14, 3: 14, 4: 6, 5: 4, 6: 4, 7: 1, 8: 10, 9: 15, 10: 10, 11: 6}
#: Number of feature points of groups 2-11.
N_FDP = sum(FDP_GROUP_SIZES.values())
#: FAPU distances are split into 1024 units; the angular unit AU is 1e-5 rad.
FAPU_DIVISOR = 1024.0
AU_RADIANS = 1e-5

# --- shared by several packages -------------------------------------------
#: Default seed of the facial database drawn from the ICT identity space
#: (its default size and truncation: studio/population/database.py).
DATABASE_SEED = 20261214
#: Exaggeration factors the caricature accepts: 0 is the mean face (the
#: extreme anti-caricature), 1 the face itself; beyond 4 faces leave anything
#: human and the calibration folds.
CARICATURE_MAX_FACTOR = 4.0
#: Longest text one speech clip takes (characters, about 1 minute of speech
#: per 1,000): beyond it a clip is better made in parts.
SPEECH_MAX_CHARS = 100_000
#: A photo's landmarks must show at least this many points to be fitted (a
#: profile shows about half of the 68; the camera needs a few off-plane ones).
#: Checked when a landmark file is read and again by the photo fit.
PHOTO_MIN_VISIBLE = 12
