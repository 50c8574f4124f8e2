"""The MPEG-4 ``.fap`` text file (as read and written by the open Xface player).

Layout::

    # comment lines start with '#'
    2.1 <name> <fps> <number of frames>
    <68 mask flags, 0/1, one per FAP 1..68>
    <frame number> <values of the masked FAPs, in FAP order>
    ... (a mask line and a data line per frame)

FAP 1 (viseme) takes 4 values: select1 select2 blend def; FAP 2
(expression) takes 6: select1 intensity1 select2 intensity2 init def. Every
low-level FAP takes one value in its FAPU. A FAP not masked in a frame keeps
its value from the previous frame (0 before the first), as a decoder holds
untransmitted parameters.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base.errors import DataFileError
from ..base.atomic import write_bytes_atomic
from ..base.datafile import read_text
from ..animation.track import MAX_FPS, MAX_FRAMES, MIN_FPS, N_FAPS, FapTrack

#: A frame's two lines take at most about 600 bytes (all 68 FAPs masked).
MAX_BYTES = 64 << 20


#: Largest magnitude of a whole number in a .fap file (they are small codes and intensities).
MAX_INT = 2**31 - 1


def _ints(tokens, where):
    try:
        values = [int(t) for t in tokens]
    except ValueError:
        raise DataFileError(f"{where}: expected whole numbers, got {' '.join(tokens)!r}") from None
    if any(abs(v) > MAX_INT for v in values):
        raise DataFileError(f"{where}: a whole number beyond ±{MAX_INT}")
    return values


def parse_fap(text: str, where: str = "FAP file") -> FapTrack:
    """Parse the text of a .fap file.

    Raises
    ------
    DataFileError
        One line naming the file, the line number and the problem.
    """
    # tokens are split a line at a time: a list of every line's tokens would
    # take ten times the text's size
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise DataFileError(f"{where}: empty (no header line)")
    n, head = lines[0][0], lines[0][1].split()
    if len(head) != 4:
        raise DataFileError(f"{where}: line {n}: the header must be '<version> <name> <fps> <frames>', "
                            f"got {len(head)} fields")
    version, name = head[0], head[1]
    try:
        float(version)
        fps = float(head[2])
        count = int(head[3])
    except ValueError:
        raise DataFileError(f"{where}: line {n}: version and fps must be numbers, frames a whole number") from None
    if not np.isfinite(fps) or not MIN_FPS <= fps <= MAX_FPS:
        raise DataFileError(f"{where}: line {n}: fps must be {MIN_FPS:g} to {MAX_FPS:g}, not {head[2][:40]}")
    if not 0 <= count <= MAX_FRAMES:
        raise DataFileError(f"{where}: line {n}: frame count must be 0..{MAX_FRAMES:,} (an hour at 30 fps; "
                            f"longer streams: split them), not {head[3][:40]}")
    body = lines[1:]
    if len(body) != 2 * count:
        raise DataFileError(f"{where}: the header promises {count} frames ({2 * count} lines after it), "
                            f"the file has {len(body)}")
    track = FapTrack.empty(count, fps)
    track.name, track.version = name, version
    track.masks = np.zeros((count, N_FAPS), dtype=bool)
    held = np.zeros(N_FAPS + 1)
    vis = np.zeros(3, dtype=int)
    expr = np.zeros(4, dtype=int)
    for f in range(count):
        (nm, mask_line), (nd, data_line) = body[2 * f], body[2 * f + 1]
        mask_tokens, data = mask_line.split(), data_line.split()
        if len(mask_tokens) != N_FAPS:
            raise DataFileError(f"{where}: line {nm}: a mask line has {N_FAPS} flags, this one {len(mask_tokens)}")
        if any(t not in ("0", "1") for t in mask_tokens):
            raise DataFileError(f"{where}: line {nm}: mask flags must be 0 or 1")
        mask = np.array([t == "1" for t in mask_tokens])
        need = 1 + 4 * mask[0] + 6 * mask[1] + int(mask[2:].sum())
        if len(data) != need:
            raise DataFileError(f"{where}: line {nd}: the mask asks for {need - 1} values after the frame "
                                f"number, the line has {len(data) - 1}")
        try:
            frame_no = int(data[0])
        except ValueError:
            raise DataFileError(f"{where}: line {nd}: the frame number {data[0]!r} is not a whole number") from None
        if frame_no < 0:
            raise DataFileError(f"{where}: line {nd}: negative frame number {frame_no}")
        pos = 1
        if mask[0]:
            s1, s2, blend, _ = _ints(data[pos:pos + 4], f"{where}: line {nd} (FAP 1)")
            vis = np.array([s1, s2, blend])
            pos += 4
        if mask[1]:
            e1, i1, e2, i2, _, _ = _ints(data[pos:pos + 6], f"{where}: line {nd} (FAP 2)")
            expr = np.array([e1, i1, e2, i2])
            pos += 6
        for number in np.flatnonzero(mask[2:]) + 3:
            token = data[pos]
            try:
                value = float(token)
            except ValueError:
                raise DataFileError(f"{where}: line {nd}: FAP {number} value {token!r} is not a number") from None
            if not np.isfinite(value):
                raise DataFileError(f"{where}: line {nd}: FAP {number} value {token!r} is not finite")
            held[number] = value
            pos += 1
        track.values[f] = held
        track.visemes[f] = vis
        track.expressions[f] = expr
        track.masks[f] = mask
    return track


def read_fap(path: str | Path) -> FapTrack:
    """Read and validate a .fap file."""
    path = Path(path)
    return parse_fap(read_text(path, "FAP file", max_bytes=MAX_BYTES), path.name)


def fap_text(track: FapTrack) -> str:
    """The .fap text of a track; masks every FAP the track ever uses."""
    used = np.zeros(N_FAPS, dtype=bool)
    used[0] = bool(track.visemes.any())
    used[1] = bool(track.expressions.any())
    used[2:] = np.any(track.values[:, 3:] != 0, axis=0)
    mask_line = " ".join("1" if u else "0" for u in used)
    name = "_".join(str(track.name).split()) or "face-studio"  # one header field
    out = ["# written by Face Studio", f"{track.version} {name} {track.fps:g} {len(track)}"]
    for f in range(len(track)):
        out.append(mask_line)
        row = [str(f)]
        if used[0]:
            s1, s2, blend = track.visemes[f]
            row += [str(int(s1)), str(int(s2)), str(int(blend)), "1"]
        if used[1]:
            e1, i1, e2, i2 = track.expressions[f]
            row += [str(int(e1)), str(int(i1)), str(int(e2)), str(int(i2)), "0", "1"]
        for number in np.flatnonzero(used[2:]) + 3:
            row.append(str(int(round(track.values[f, number]))))
        out.append(" ".join(row))
    return "\n".join(out) + "\n"


def write_fap(path: str | Path, track: FapTrack) -> Path:
    """Write a .fap file atomically."""
    return write_bytes_atomic(path, fap_text(track).encode("ascii"))
