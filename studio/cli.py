"""``face-studio``: the command line. A thin layer over :class:`studio.studio.Studio`."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from . import __version__
from .base.errors import StudioError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _formats(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _positive_int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _setting(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


FORCE_HELP = ("write into a non-empty folder that is not this command's earlier output, or replace an "
              "existing file (files of the same names are replaced; nothing else is touched)")


def _force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true", help=FORCE_HELP)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="face-studio", description="Procedural, animatable 3D human faces.")
    parser.add_argument("--version", action="version", version=f"face-studio {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("random", help="random faces within ±k SD of the population")
    p.add_argument("--count", type=_positive_int, default=1, help="number of faces (default 1)")
    p.add_argument("--seed", type=_positive_int, default=0, help="seed; face i depends on (seed, i) only")
    p.add_argument("--sigma", type=_number, default=3.0, help="truncation per PCA component, in SD (default 3)")
    p.add_argument("--out", required=True, help="output folder")
    _force(p)
    p.add_argument("--formats", type=_formats, default="fdp,obj,glb,ply,png",
                   help="comma-separated: fdp,obj,glb,ply,png (default all)")
    p.add_argument("--size", type=_positive_int, default=512, help="render size in pixels (default 512)")

    p = sub.add_parser("crowd", help="thousands to millions of distinct random faces on Dask, resumable")
    p.add_argument("--count", type=_positive_int, required=True, help="number of faces")
    p.add_argument("--out", required=True, help="crowd folder (run again with the same arguments to resume)")
    _force(p)
    p.add_argument("--seed", type=_positive_int, default=0, help="seed (default 0)")
    p.add_argument("--sigma", type=_number, default=3.0, help="truncation per PCA component, in SD (default 3)")
    p.add_argument("--min-distance", type=_number, default=0.0,
                   help="least Mahalanobis distance between two faces, SD units (default 0: any)")
    p.add_argument("--range", dest="ranges", action="append", default=[], metavar="MEASURE=LOW:HIGH",
                   help="keep faces whose identikit measure lies in a range, in its unit "
                        "(e.g. nose_length=45:55); repeat for more")
    p.add_argument("--formats", type=_formats, default="fdp,glb,png",
                   help="per face, comma-separated: fdp (always), glb, png (a 128² thumbnail); default all")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=_positive_int, help="local worker processes (default: one per core)")
    p.add_argument("--shard-size", type=_positive_int, default=100, help="faces per task (default 100)")

    p = sub.add_parser("identikit", help="a face from slider values and shape choices")
    p.add_argument("--set", dest="settings", action="append", type=_setting, default=[], metavar="NAME=VALUE",
                   help="a slider (nose_length=70%% of the population's range, or nose_length=52mm), "
                        "a shape (face_shape=oval, chin_shape=square) or a look (skin_tone=tan, "
                        "eye_color=green, eyebrow_thickness=1.5); repeat for more")
    p.add_argument("--list", action="store_true", help="list the sliders, shapes and looks, then stop")
    p.add_argument("--out", help="output folder")
    _force(p)
    p.add_argument("--name", default="identikit", help="file name stem (default identikit)")
    p.add_argument("--formats", type=_formats, default="fdp,obj,glb,ply,png",
                   help="comma-separated: fdp,obj,glb,ply,png (default all)")
    p.add_argument("--size", type=_positive_int, default=512, help="render size in pixels (default 512)")

    p = sub.add_parser("photo", help="a face from one photo (landmarks detected or given)")
    p.add_argument("image", help="the photo (JPEG, PNG, ...)")
    p.add_argument("--out", required=True, help="output folder")
    _force(p)
    p.add_argument("--landmarks", help="68-point landmarks (.pts or .json) instead of detecting them")
    p.add_argument("--face", type=_positive_int, default=None,
                   help="which detected face, 0 = the largest and most frontal (default)")
    p.add_argument("--profile", metavar="IMG2",
                   help="a second photo of the same person, profile or three-quarter view, to pin the depth")
    p.add_argument("--profile-landmarks", metavar="FILE",
                   help="the profile's 68 landmarks (.pts, or .json with null for points not seen) "
                        "instead of detecting them")
    p.add_argument("--detector", default="mediapipe", help="landmark detector (default mediapipe)")
    p.add_argument("--formats", type=_formats, default="fdp,obj,glb,ply,png",
                   help="comma-separated: fdp,obj,glb,ply,png (default all)")
    p.add_argument("--size", type=_positive_int, default=512, help="render size in pixels (default 512)")

    p = sub.add_parser("app", help="serve the studio app (Streamlit) in the browser")
    p.add_argument("--port", type=_positive_int, default=8501, help="TCP port (default 8501)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, this machine only)")
    p.add_argument("--browser", action="store_true", help="open a browser tab")

    p = sub.add_parser("caricature", help="a caricature (factor > 1) or anti-caricature (< 1) of a face")
    p.add_argument("face", help="the face: an FDP file (.fdp.json)")
    p.add_argument("--factor", type=_number,
                   help="exaggeration: 1 the face itself, 1.5 a caricature, 0.5 halfway to the mean face (0..4)")
    p.add_argument("--top", type=_positive_int, default=None,
                   help="exaggerate only the face's TOP most distinctive proportions")
    p.add_argument("--proportions", type=_formats, default=None,
                   help="exaggerate these proportions (comma-separated names; --list shows them)")
    p.add_argument("--list", action="store_true", help="list the face's proportions (z-scores) and stop")
    p.add_argument("--out", help="output folder")
    _force(p)
    p.add_argument("--name", default=None, help="file name stem (default: the face's, + _caricature)")
    p.add_argument("--formats", type=_formats, default="fdp,obj,glb,ply,png",
                   help="comma-separated: fdp,obj,glb,ply,png (default all)")
    p.add_argument("--size", type=_positive_int, default=512, help="render size in pixels (default 512)")

    p = sub.add_parser("expression-mix", help="a face showing a weighted mix of the six basic expressions")
    p.add_argument("face", help="an FDP file (.fdp.json) from any generator")
    p.add_argument("weights", nargs="+", metavar="NAME=WEIGHT",
                   help="joy, sadness, anger, fear, disgust or surprise = 0..1 (1: full intensity), e.g. joy=0.6")
    p.add_argument("--out", required=True, help="output folder")
    _force(p)
    p.add_argument("--method", default="displacement", choices=("displacement", "muscles"),
                   help="the mesh written: ICT scans transferred as displacements (default) or the muscle rig")
    p.add_argument("--formats", type=_formats, default=("png", "glb"),
                   help="comma list of png (neutral | displacement | muscles), obj, glb, ply (default png,glb)")
    p.add_argument("--size", type=_positive_int, default=512, help="picture size per view (default 512)")

    p = sub.add_parser("blendshapes", help="export a face with its 52 ARKit blendshapes and 14 visemes (GLB)")
    p.add_argument("face", help="an FDP file (.fdp.json) from any generator")
    p.add_argument("--out", required=True, help="output .glb (glTF 2.0, morph targets named as ARKit / viseme_NN)")
    _force(p)

    p = sub.add_parser("calibrate", help="calibrate the generic face to an FDP file")
    p.add_argument("fdp_file", help="an FDP file (.fdp.json)")
    p.add_argument("--out", required=True, help="output folder")
    _force(p)
    p.add_argument("--formats", type=_formats, default="obj,glb,ply,png", help="comma-separated output formats")
    p.add_argument("--size", type=_positive_int, default=512, help="render size in pixels")

    p = sub.add_parser("database", help="build the facial database and its statistics")
    p.add_argument("--count", type=_positive_int, default=500, help="faces (default 500)")
    p.add_argument("--seed", type=_positive_int, default=None, help="seed (default: the studio's)")
    p.add_argument("--sigma", type=_number, default=3.0, help="per-mode truncation in SD (default 3)")
    p.add_argument("--out", required=True, help="output folder")
    _force(p)

    p = sub.add_parser("gallery", help="regenerate the gallery pictures")
    p.add_argument("--out", default=None, help="output folder (default: the checkout's gallery/)")
    _force(p)

    for command, helptext, what, what_help, level, level_type, default, level_help in (
            ("expression", "render a face with one of the six basic expressions", "name",
             "joy, sadness, anger, fear, disgust or surprise", "--intensity", _number, 63,
             "MPEG-4 intensity 0..63 (default 63)"),
            ("viseme", "render a face saying one of the 14 MPEG-4 visemes", "viseme",
             "1..14, or one of its phonemes in generic_face/visemes.toml (p, A:, tS, ...)", "--amount", _number, 1.0,
             "fraction of the full mouth shape, 0..1 (default 1)")):
        p = sub.add_parser(command, help=helptext)
        p.add_argument("face", help="an FDP file (.fdp.json) from any generator")
        p.add_argument(what, help=what_help)
        p.add_argument(level, type=level_type, default=default, help=level_help)
        p.add_argument("--out", required=True, help="output PNG, or .obj/.glb/.ply for the mesh")
        _force(p)
        p.add_argument("--view", default="front", help="front, three_quarter or profile (PNG only)")
        p.add_argument("--size", type=_positive_int, default=512, help="image size in pixels")

    p = sub.add_parser("animate", help="animate a face from a .fap stream")
    p.add_argument("face", help="an FDP file (.fdp.json) from any generator")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--fap", help="an MPEG-4 .fap file")
    src.add_argument("--trajectory", help="a feature-point trajectory file (.json, see the README)")
    p.add_argument("--out", required=True, help="clip.mp4, clip.gif, clip.glb (animated glTF), or a folder for PNG frames")
    _force(p)
    p.add_argument("--view", default="front", help="front, three_quarter or profile")
    p.add_argument("--size", type=_positive_int, default=512, help="frame size in pixels (default 512)")
    p.add_argument("--antialias", action="store_true",
                   help="4x multisampled frames: smoother edges, about half the speed")

    p = sub.add_parser("speak", help="a face saying a text: video with sound, FAP track, animated GLB")
    p.add_argument("face", help="an FDP file (.fdp.json) from any generator")
    p.add_argument("text", nargs="?", help="what to say (UTF-8); or --text-file")
    p.add_argument("--text-file", help="read the text from a UTF-8 file ('-': standard input)")
    p.add_argument("--out", action="append", required=True,
                   help="clip.mp4 (H.264 + AAC), clip.gif, speech.wav, track.fap or clip.glb; repeat for several")
    _force(p)
    p.add_argument("--voice", default="en-us", help="espeak-ng voice: a language code (en-us, de, fr, ...)")
    p.add_argument("--rate", type=_number, default=175, help="words per minute (default 175)")
    p.add_argument("--expression", default=None, help="held while speaking, name:intensity 0..63 (e.g. joy:30)")
    p.add_argument("--fps", type=_number, default=30, help="frames per second (default 30)")
    p.add_argument("--size", type=_positive_int, default=512, help="frame size in pixels (default 512)")
    p.add_argument("--view", default="front", help="front, three_quarter or profile")
    p.add_argument("--seed", type=_positive_int, default=0, help="blinks and head motion (default 0)")
    p.add_argument("--list-voices", action="store_true", help="list espeak-ng's voices and stop")

    p = sub.add_parser("fit-muscles", help="fit the muscles to the ICT action-unit scans and print the table")
    p.add_argument("--write", action="store_true", help="also rewrite generic_face/au_presets.toml")

    sub.add_parser("info", help="data provenance, model size and the generic face's FAPUs")
    return parser


def _progress_bar(total: int, label: str):
    """A tqdm bar on stderr (terminals only), opened when the first face is done."""
    from tqdm import tqdm

    bar = None

    def update(done: int, _total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=label, unit="face", file=sys.stderr,
                       disable=True if total <= 1 else None)
        bar.update(done - bar.n)
        if done >= _total:
            bar.close()

    return update


def _warn(message: str) -> None:
    print(f"face-studio: warning: {message}", file=sys.stderr)


def _progress_bar_units(total: int, desc: str, unit: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=None)


def _progress_bar_frames(total: int):
    return _progress_bar_units(total, "frames", "frame")


def run(args: argparse.Namespace) -> int:
    if args.command == "app":
        from .app.launch import app_command, run_app

        app_command(args.port, args.host)  # validate before starting anything
        print(f"face-studio app: http://{args.host}:{args.port}/ (Ctrl+C stops it)")
        return run_app(args.port, args.host, args.browser)
    from .face import check_formats
    from .base.output import OutputFile, OutputFolder, check_name
    from .studio import Studio

    studio = Studio()
    if args.command == "random":
        result = studio.write_random(args.out, args.count, args.seed, args.sigma, args.formats, args.size,
                                     progress=_progress_bar(args.count, "random faces"), force=args.force)
        print(f"wrote {len(result.faces)} face(s) to {result.out}"
              + (f"; contact sheet {result.contact_sheet}" if result.contact_sheet else ""))
    elif args.command == "crowd":
        from .crowd.plan import parse_range
        from .crowd.run import run_crowd

        ranges = dict(parse_range(r) for r in args.ranges)
        result = run_crowd(studio, args.out, args.count, args.seed, args.sigma, args.min_distance, ranges,
                           args.formats, args.scheduler, args.workers, args.shard_size,
                           progress=lambda total: _progress_bar_units(total, "faces", "face"), force=args.force)
        print(f"crowd of {result.count} faces in {result.out}: {result.made_shards} shard(s) made, "
              f"{result.skipped_shards} already done; closest pair {result.closest_pair:.2f} SD; "
              f"manifest {result.manifest}")
    elif args.command == "identikit":
        if args.list:
            print(studio.identikit_table())
            return 0
        if not args.out:
            raise StudioError("identikit needs --out (or --list)")
        settings = dict(args.settings)
        if len(settings) != len(args.settings):
            raise StudioError("a setting is given twice")
        name = check_name(args.name, "--name")
        formats = check_formats(args.formats)
        target = OutputFolder(args.out, "identikit", args.force)  # before the identikit space is built
        face = studio.identikit_from_settings(settings, name=name)
        files = face.save(target, formats, args.size)
        for miss in face.generator["unmet"]:
            _warn(f"not met: {miss['request']}: wanted {miss['wanted']}, got {miss['got']}")
        asked = sum(len(v) for v in face.generator["requests"].values())
        met = asked - len(face.generator["unmet"])
        print(f"identikit face ({face.generator['source']}): {met} of {asked} requests met, Mahalanobis distance "
              f"{face.mahalanobis:.2f}; wrote {len(files)} files to {args.out}")
    elif args.command == "photo":
        face, files = studio.write_photo(args.out, args.image, args.landmarks, args.face, args.detector,
                                         args.formats, args.size, args.profile, args.profile_landmarks,
                                         force=args.force)
        g = face.generator
        for doubt in g.get("fit_warnings", ()):
            _warn(doubt)
        side = g.get("profile")
        also = "" if side is None else (f"; profile from {side['landmarks']} landmarks at yaw "
                                        f"{side['yaw_pitch_roll_deg'][0]:.0f} deg")
        print(f"photo face from {g['landmarks']} landmarks: reprojection error {g['nme']:.3f} of the eye "
              f"distance, yaw/pitch/roll {', '.join(f'{v:.0f}' for v in g['yaw_pitch_roll_deg'])} deg{also}; "
              f"wrote {len(files)} files to {args.out}")
    elif args.command == "caricature":
        import numpy as np

        if not args.list:
            if not args.out or args.factor is None:
                raise StudioError("--factor and --out are required (or --list)")
            name = None if args.name is None else check_name(args.name, "--name")
            formats = check_formats(args.formats)
            target = OutputFolder(args.out, "caricature", args.force)  # before any work
        face = studio.load_face(args.face)
        stats = studio.proportion_stats
        if args.list:
            z = stats.z(face.fdps)
            for k in np.argsort(-np.abs(z), kind="stable"):
                print(f"{stats.proportions.names[k]:32s} {z[k]:+6.2f} SD   {stats.proportions.labels[k]}")
            return 0
        made, c = studio.caricature(face, args.factor, args.top, args.proportions)
        if name:
            made.name = name
        files = made.save(target, formats, args.size)
        folds = made.calibration.folds_left
        print(f"{c.mode} caricature x{c.factor:g} of {args.face}: distinctiveness {np.linalg.norm(c.z_before):.2f} -> "
              f"{c.distinctiveness:.2f} SD, Mahalanobis {face.mahalanobis:.2f} -> {made.mahalanobis:.2f}, "
              f"{folds} flipped triangles, skin inside the eyes or teeth {made.calibration.penetration_mm:.2f} mm; "
              f"wrote {len(files)} files to {args.out}")
    elif args.command == "expression-mix":
        from .animation.jobs import write_expression_mix

        files, weights = write_expression_mix(studio, args.face, args.weights, args.out, args.method, args.formats,
                                              args.size, force=args.force)
        mix = ", ".join(f"{k} {w:g}" for k, w in weights.items())
        print(f"{args.method} mix ({mix}) of {args.face}: wrote {len(files)} files to {args.out}")
    elif args.command == "blendshapes":
        OutputFile(args.out, args.force, (".glb",), "blendshapes output")  # before the face is built
        face = studio.load_face(args.face)
        path, names = face.write_blendshapes(args.out, force=args.force)
        print(f"wrote {path}: {len(names)} morph targets ({sum(not n.startswith('viseme_') for n in names)} ARKit, "
              f"{sum(n.startswith('viseme_') for n in names)} visemes){', textured' if face.texture is not None else ''}")
    elif args.command == "calibrate":
        formats = check_formats(("fdp",) + tuple(f for f in args.formats if f != "fdp"))
        target = OutputFolder(args.out, "calibrate", args.force)  # before any work
        face = studio.load_face(args.fdp_file)
        files = face.save(target, formats, args.size)
        cal = face.calibration
        print(f"calibrated {args.fdp_file}: max feature-point error {cal.max_error_mm:.4f} mm, "
              f"Mahalanobis distance {face.mahalanobis:.2f}; wrote {len(files)} files to {args.out}")
    elif args.command == "database":
        from .base.constants import DATABASE_SEED

        seed = DATABASE_SEED if args.seed is None else args.seed
        files = studio.write_database(args.out, args.count, seed, args.sigma, force=args.force)
        print(f"wrote the database of {args.count} faces: " + ", ".join(p.name for p in files))
    elif args.command == "gallery":
        from .base.paths import data_root

        # the checkout's gallery/ also holds the app's screenshots: its pictures
        # are replaced by name there (they are the project's, in git)
        out = Path(args.out) if args.out else data_root() / "gallery"
        files = studio.write_gallery(out, force=args.force or not args.out)
        print("wrote " + ", ".join(str(p) for p in files))
    elif args.command == "expression":
        from .animation.jobs import write_expression

        path = write_expression(studio, args.face, args.name, args.intensity, args.out, args.view, args.size,
                                force=args.force)
        print(f"wrote {path}")
    elif args.command == "viseme":
        from .animation.jobs import write_viseme

        path = write_viseme(studio, args.face, args.viseme, args.amount, args.out, args.view, args.size,
                            force=args.force)
        print(f"wrote {path}")
    elif args.command == "animate":
        from .animation.jobs import write_animation

        path, frames = write_animation(studio, args.face, args.fap, args.out, args.view, args.size,
                                       progress=_progress_bar_frames, warn=_warn, trajectory_path=args.trajectory,
                                       antialias=args.antialias, force=args.force)
        print(f"wrote {path} ({frames} frames)")
    elif args.command == "speak":
        if args.list_voices:
            from .speech.tts import voices

            for v in voices():
                print(f"{(v.languages or ('',))[0]:16s} {v.identifier:28s} {v.name}")
            return 0
        from .speech.clip import write_speech

        if (args.text is None) == (args.text_file is None):
            raise StudioError("give the text or --text-file, not both")
        text = args.text
        if args.text_file is not None:
            from .base.constants import SPEECH_MAX_CHARS
            from .base.datafile import read_bytes, read_stream

            limit = 4 * SPEECH_MAX_CHARS  # UTF-8: at most 4 bytes a character
            text = (read_stream(sys.stdin.buffer, "standard input", "text", limit) if args.text_file == "-"
                    else read_bytes(args.text_file, "text file", limit))
        clip = write_speech(studio, args.face, text, args.out, args.voice, args.rate, args.expression, args.fps,
                            args.size, args.view, args.seed, progress=_progress_bar_frames, force=args.force)
        print(f"{clip.duration:.2f} s of speech, {clip.phonemes} phonemes, {clip.frames} frames; wrote "
              + ", ".join(str(p) for p in clip.files))
    elif args.command == "fit-muscles":
        from .animation.fit import fit_action_units, fit_table, presets_document
        from .base.atomic import write_bytes_atomic
        from .base.paths import generic_face_dir

        fits = fit_action_units()
        print(fit_table(fits))
        if args.write:
            from .animation.rig import FaceRig

            names = FaceRig(studio.mesh.vertices).muscle_names
            path = write_bytes_atomic(generic_face_dir() / "au_presets.toml",
                                      presets_document(fits, names).encode())
            print(f"wrote {path}")
    elif args.command == "info":
        from .generic.fapu import compute_fapu
        from .generic.mesh import archive_path, archive_sha256

        m = studio.model
        fapu = compute_fapu(studio.feature_points.positions(studio.mesh.vertices))
        print(f"face-studio {__version__}")
        print(f"generic face: {archive_path()} (sha256 {archive_sha256()[:16]}...), "
              f"{studio.mesh.n_vertices} vertices, {studio.mesh.n_modes} identity modes")
        print(f"feature points: {len(studio.feature_points)}; measures: {', '.join(studio.measures.names)}")
        print(f"FDP model: {m.n_components} components, {m.explained.sum():.1%} of the variance, "
              f"fit on {m.meta.get('database_faces')} faces")
        print("generic FAPUs (mm): " + ", ".join(f"{k} {v:.2f}" for k, v in fapu.to_dict().items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (already printed)
        return int(exc.code or 0)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except StudioError as exc:
        print(f"face-studio: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # e.g. the disk filled up mid-run: nothing partial is left behind
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"face-studio: error: cannot write{where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("face-studio: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
