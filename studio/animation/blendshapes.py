"""A face's own blendshapes: Apple's 52 ARKit shapes and the 14 MPEG-4 visemes.

The ARKit shapes are the ICT expression scans mapped by
``generic_face/arkit_blendshapes.toml`` and transferred to the face as
FAPU-scaled displacements (:mod:`.expression_transfer`); ``tongueOut``, which
the scans lack, is the face's muscle rig pushing the tongue tip forward
(FAP 45's actuator) out past the lips, the jaw dropped to let it out. The visemes are the
rig's own mouth shapes (generic_face/visemes.toml). All are offsets from the
face's neutral mesh, ready to be morph targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..base.errors import DataFileError
from ..base.datafile import DataFormat, entries, file_label, load_versioned_toml, named_tables, table
from ..base.paths import generic_face_dir

#: Jaw opening (rad) of the ``tongueOut`` blendshape: the tongue cannot pass
#: closed teeth, and ARKit captures show the jaw dropping as it comes out.
TONGUE_JAW_OPEN = 0.12
#: How far (mm) the ``tongueOut`` tongue tip reaches in front of the lips.
TONGUE_OUT_PAST_LIPS_MM = 10.0
#: The tongue's thrust fades from full to nothing over this height (mm),
#: centred on the lower lip, so the floor of the mouth stays behind the chin.
TONGUE_OUT_FADE_MM = 8.0

FILE_NAME = "arkit_blendshapes.toml"
ARKIT_COUNT = 52
#: The rig's actuator that makes ``tongueOut`` (FAP 45, thrust_tongue_tip).
TONGUE_ACTUATOR = "tongue_tip_forward"
#: The kind of ``generic_face/arkit_blendshapes.toml``.
FORMAT = DataFormat("face-studio-arkit-blendshapes", 1, "the ARKit blendshapes from the ICT shapes", table(
    shape=entries("name", "ict")))


@dataclass(frozen=True)
class ArkitShape:
    name: str
    ict: tuple[str, ...]  #: ICT expression shapes summed; empty: not in the ICT model


def parse_arkit_shapes(doc: dict, ict_names: tuple[str, ...],
                       where: str = f"generic_face/{FILE_NAME}") -> tuple[ArkitShape, ...]:
    """Validate the table against the ICT expression names."""
    out, seen = [], set()
    for label, name, e in named_tables(doc, "shape", where):
        if name in seen:
            raise DataFileError(f"{label}: {name} is listed twice")
        seen.add(name)
        ict = e.get("ict", [])
        if not isinstance(ict, list) or not all(isinstance(x, str) for x in ict):
            raise DataFileError(f"{label}: ict must be a list of ICT shape names")
        unknown = [x for x in ict if x not in ict_names]
        if unknown:
            raise DataFileError(f"{label}: unknown ICT shape(s) {', '.join(unknown)}")
        out.append(ArkitShape(name, tuple(ict)))
    if len(out) != ARKIT_COUNT:
        raise DataFileError(f"{where}: {len(out)} shapes; ARKit has {ARKIT_COUNT}")
    return tuple(out)


@lru_cache(maxsize=2)
def load_arkit_shapes(path: str | None = None) -> tuple[ArkitShape, ...]:
    from ..generic.mesh import load_generic_mesh

    source = Path(path) if path else generic_face_dir() / FILE_NAME
    return parse_arkit_shapes(load_versioned_toml(source, FORMAT), load_generic_mesh().expression_names,
                              file_label(source))


def arkit_deltas(expression_names: tuple[str, ...], expression_deltas: np.ndarray,
                 shapes: tuple[ArkitShape, ...]) -> tuple[tuple[str, ...], np.ndarray]:
    """The ARKit shapes the ICT model has, as vertex offsets.

    Parameters
    ----------
    expression_names : tuple of str
    expression_deltas : (E, V, 3) float
        ICT expression offsets at weight 1 (mm).
    shapes : tuple of ArkitShape

    Returns
    -------
    names : tuple of str
        The ARKit names with an ICT source, in table order.
    deltas : (K, V, 3) float32
    """
    index = {n: k for k, n in enumerate(expression_names)}
    have = [s for s in shapes if s.ict]
    deltas = np.stack([expression_deltas[[index[x] for x in s.ict]].sum(axis=0) for s in have]).astype(np.float32)
    return tuple(s.name for s in have), deltas


def tongue_out(animator) -> np.ndarray:
    """(V, 3) ``tongueOut`` offsets (mm): the tongue tip thrust forward until it
    is ``TONGUE_OUT_PAST_LIPS_MM`` in front of the lips,
    the jaw dropped by ``TONGUE_JAW_OPEN`` to let it pass.

    The rig's actuators are linear, so the thrust actuator is scaled past its
    speech range (which keeps the tip behind the teeth) to reach out.
    """
    rig = animator.rig
    names = rig.muscle_names
    if TONGUE_ACTUATOR not in names:
        raise DataFileError(f"the rig has no {TONGUE_ACTUATOR} actuator (generic_face/actuators.toml)")
    k = names.index(TONGUE_ACTUATOR)
    st = rig.neutral()
    st.jaw_open = TONGUE_JAW_OPEN
    opened = rig.deform(st)  # the jaw is a joint; the thrust is linear on top of it
    fdps = rig.fdps
    lips = fdps.selector[[fdps.index("8.1"), fdps.index("8.2")]]
    lip_z = float((lips @ opened)[:, 2].max())
    # the tip: the vertex the actuator carries forward most
    forward = rig.basis[k][:, 2].astype(np.float64)
    j = int(np.argmax(forward))
    if forward[j] <= 0:
        raise DataFileError(f"{TONGUE_ACTUATOR} does not move the tongue forward")
    c = max(lip_z + TONGUE_OUT_PAST_LIPS_MM - opened[j, 2], 0.0) / forward[j]
    # Only what lies above the lower lip comes out between the lips: the
    # thrust fades out below it (else the floor of the mouth would pass
    # through the chin).
    lower_lip_y = float((fdps.selector[fdps.index("8.2")] @ opened)[0, 1])
    fade = np.clip((opened[:, 1] - lower_lip_y + 0.5 * TONGUE_OUT_FADE_MM) / TONGUE_OUT_FADE_MM, 0.0, 1.0)
    return opened - rig.rest + c * fade[:, None] * rig.basis[k].astype(np.float64)


def face_blendshapes(transfer, animator, scan_names: tuple[str, ...], scan_deltas: np.ndarray,
                     shapes: tuple[ArkitShape, ...] | None = None) -> tuple[list[str], np.ndarray]:
    """A face's 52 ARKit shapes and 14 visemes as offsets from its neutral mesh.

    Parameters
    ----------
    transfer : ExpressionTransfer
        The face's FAPU scaling of the mean face's displacements.
    animator : FaceAnimator
        The face's rig (``tongueOut`` and the visemes).
    scan_names : tuple of str
    scan_deltas : (E, V, 3) float
        The ICT expression shapes at weight 1 (mm, model frame).

    Returns
    -------
    names : list of str
        ARKit names in the table's (alphabetical) order, then ``viseme_01`` ... ``viseme_14``.
    fields : (66, V, 3) float32
    """
    from .faps import load_visemes

    shapes = shapes or load_arkit_shapes()
    have, deltas = arkit_deltas(scan_names, scan_deltas, shapes)
    scanned = dict(zip(have, transfer.apply(deltas).astype(np.float32)))
    names, fields = [], []
    for s in shapes:
        names.append(s.name)
        fields.append(scanned[s.name] if s.ict else tongue_out(animator).astype(np.float32))
    rest = animator.rig.rest
    for number in sorted(load_visemes()):
        names.append(f"viseme_{number:02d}")
        fields.append((animator.viseme(number) - rest).astype(np.float32))
    return names, np.stack(fields)
