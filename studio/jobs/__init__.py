"""The jobs: each command that writes files, one module each.

A job takes a typed request (a frozen dataclass of what the user asked for),
checks all of it before any slow loading, does the work with a
:class:`~studio.studio.Studio`, writes its files by the output rule
(:mod:`studio.base.output`) through the formats package
(:mod:`studio.formats`), and returns a typed result. The front ends
(:mod:`studio.cli`, :mod:`studio.app`) only collect input and call jobs.

========================  ====================================================
module                    command
========================  ====================================================
:mod:`.random`            ``random``: random faces, a contact sheet, a manifest
:mod:`.crowd`             ``crowd``: a crowd on Dask (shards: :mod:`.crowd_shard`)
:mod:`.identikit`         ``identikit``: a face from sliders and shapes
:mod:`.photo`             ``photo``: a face from a photo (and a profile photo)
:mod:`.caricature`        ``caricature``
:mod:`.calibrate`         ``calibrate``: the generic face calibrated to an FDP file
:mod:`.expression_mix`    ``expression-mix``
:mod:`.blendshapes`       ``blendshapes``: ARKit shapes and visemes as glTF morph targets
:mod:`.pose`              ``expression`` and ``viseme`` stills
:mod:`.animate`           ``animate``: a .fap stream or a trajectory to a clip
:mod:`.speak`             ``speak``: text to a clip with sound, a .fap, a WAV, a GLB
:mod:`.database`          ``database``: the facial database and its statistics
:mod:`.gallery`           ``gallery``: the gallery's sheets and clips
:mod:`.fit_muscles`       ``fit-muscles``: the muscle presets table
:mod:`.info`              ``info``: data provenance, model size, FAPUs (writes nothing)
:mod:`.cache`             ``cache``: the built models cached on disk (``--info``, ``--clear``)
========================  ====================================================
"""
