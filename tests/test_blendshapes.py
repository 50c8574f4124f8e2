"""The ARKit blendshape table (issue 6, in progress)."""

from __future__ import annotations

import numpy as np
import pytest

from studio.animation.blendshapes import ARKIT_COUNT, arkit_deltas, load_arkit_shapes, parse_arkit_shapes
from studio.errors import DataFileError


def test_arkit_table_maps_the_ict_shapes(studio):
    shapes = load_arkit_shapes()
    assert len(shapes) == ARKIT_COUNT and len({s.name for s in shapes}) == ARKIT_COUNT
    mesh = studio.mesh
    names, deltas = arkit_deltas(mesh.expression_names, mesh.expression_deltas, shapes)
    assert len(names) == 51 and "tongueOut" not in names  # the ICT model has no tongue shape
    used = {x for s in shapes for x in s.ict}
    assert set(mesh.expression_names) - used == {"PupilDilate_L", "PupilDilate_R", "cheekRaiser_L", "cheekRaiser_R"}
    # sides: a Left shape moves the subject's left (+x) more than the right
    for side, sign in (("eyeBlinkLeft", 1), ("mouthSmileRight", -1)):
        d = np.linalg.norm(deltas[names.index(side)], axis=1)
        moved = d > 0.5 * d.max()
        assert sign * mesh.vertices[moved, 0].mean() > 10.0
    # the two-sided ARKit shapes are the sum of ICT's halves
    k = list(mesh.expression_names)
    np.testing.assert_allclose(deltas[names.index("browInnerUp")],
                               mesh.expression_deltas[k.index("browInnerUp_L")] + mesh.expression_deltas[k.index("browInnerUp_R")],
                               atol=1e-5)


def test_arkit_table_is_checked():
    ict = ("a_L", "a_R")
    good = {"shape": [{"name": f"s{k}", "ict": ["a_L"]} for k in range(ARKIT_COUNT)]}
    assert len(parse_arkit_shapes(good, ict)) == ARKIT_COUNT
    for doc, message in [({"shape": good["shape"][:3]}, "ARKit has 52"),
                         ({"shape": [{"name": "x", "ict": ["nope"]}] + good["shape"][1:]}, "unknown ICT"),
                         ({"shape": good["shape"][:1] * 52}, "twice"), ({}, "no \\[\\[shape\\]\\]")]:
        with pytest.raises(DataFileError, match=message):
            parse_arkit_shapes(doc, ict)
