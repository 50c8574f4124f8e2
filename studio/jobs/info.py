"""``face-studio info``: what the studio is built from (writes nothing)."""

from __future__ import annotations

from ..studio import Studio


def info_lines(studio: Studio) -> list[str]:
    """``face-studio info``: data provenance, model size and the generic face's FAPUs."""
    from .. import __version__
    from ..generic.fapu import compute_fapu
    from ..generic.mesh import archive_path, archive_sha256

    m = studio.model
    fapu = compute_fapu(studio.feature_points.positions(studio.mesh.vertices))
    return [f"face-studio {__version__}",
            f"generic face: {archive_path()} (sha256 {archive_sha256()[:16]}...), "
            f"{studio.mesh.n_vertices} vertices, {studio.mesh.n_modes} identity modes",
            f"feature points: {len(studio.feature_points)}; measures: {', '.join(studio.measures.names)}",
            f"FDP model: {m.n_components} components, {m.explained.sum():.1%} of the variance, "
            f"fit on {m.meta.get('database_faces')} faces",
            "generic FAPUs (mm): " + ", ".join(f"{k} {v:.2f}" for k, v in fapu.to_dict().items())]
