"""Where the studio's data folders live.

The generic face (``generic_face/``) and the rules (``rules/``) are versioned
data beside the package in a source checkout. A wheel installs them under
``<prefix>/share/face-studio``. ``FACE_STUDIO_HOME`` overrides both.
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

from .errors import DataFileError


@lru_cache(maxsize=1)
def data_root() -> Path:
    """The folder holding ``generic_face/`` and ``rules/``."""
    candidates = []
    env = os.environ.get("FACE_STUDIO_HOME")
    if env:
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parents[2])
    candidates.append(Path(sys.prefix) / "share" / "face-studio")
    for root in candidates:
        if (root / "generic_face").is_dir() and (root / "rules").is_dir():
            return root
    raise DataFileError(
        "cannot find the generic_face/ and rules/ folders; set FACE_STUDIO_HOME "
        "to the Face Studio checkout"
    )


def generic_face_dir() -> Path:
    """The vendored generic face folder."""
    return data_root() / "generic_face"


def rules_dir() -> Path:
    """The rules folder (measures, proportions, identikit rules)."""
    return data_root() / "rules"
