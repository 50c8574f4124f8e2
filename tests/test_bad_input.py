"""Regression tests for inputs an attack on the CLI found (issue 15): every one
ends in a one-line error and exit code 2, before any slow work, and reads are
bounded by the bytes actually read."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest
from PIL import Image

from studio import cli
from studio.base.errors import DataFileError, StudioError
from studio.base.datafile import load_json, read_bytes
from studio.formats.fdp_file import fdp_document, parse_fdp_text, write_fdp_file
from studio.base.paths import data_root


def run_cli(capsys, *args):
    code = cli.main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line_error(code, err, *words):
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


@pytest.fixture(scope="module")
def face_file(tmp_path_factory, random_sets):
    return write_fdp_file(tmp_path_factory.mktemp("face") / "face.fdp.json", random_sets[0])


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "fifo.json"
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("words", [
    ["calibrate", "SOURCE", "--out", "OUT"],
    ["animate", "FACE", "--fap", "SOURCE", "--out", "OUT/x.mp4"],
    ["animate", "FACE", "--trajectory", "SOURCE", "--out", "OUT/x.mp4"],
    ["speak", "FACE", "--text-file", "SOURCE", "--out", "OUT/x.wav"],
    ["photo", "SOURCE", "--out", "OUT"],
    ["photo", "PHOTO", "--landmarks", "SOURCE", "--out", "OUT"],
])
@pytest.mark.parametrize("source", ["/dev/zero", "fifo"])
def test_devices_and_pipes_are_refused_not_read(capsys, tmp_path, face_file, fifo, words, source):
    source = fifo if source == "fifo" else source
    photo = tmp_path / "p.png"
    Image.new("RGB", (64, 64)).save(photo)
    args = [str(source) if w == "SOURCE" else str(face_file) if w == "FACE" else str(photo) if w == "PHOTO"
            else w.replace("OUT", str(tmp_path / "out")) for w in words]
    result = {}
    # a FIFO with no writer would block an open() without O_NONBLOCK: run in a
    # thread and give it a deadline, so a regression fails instead of hanging
    worker = threading.Thread(target=lambda: result.update(r=run_cli(capsys, *args)), daemon=True)
    worker.start()
    worker.join(120)
    assert not worker.is_alive(), "the read blocked"
    code, _, err = result["r"]
    one_line_error(code, err, "not a regular file")
    assert not (tmp_path / "out").exists()


def test_reads_are_bounded_by_bytes_read(tmp_path):
    big = tmp_path / "big.json"
    big.write_bytes(b" " * 1001)
    with pytest.raises(DataFileError, match="more than 1,000 bytes"):
        read_bytes(big, "file", 1000)
    assert read_bytes(big, "file", 1001) == b" " * 1001


def test_stdin_text_is_bounded(tmp_path, face_file):
    code = ("import sys; from studio import cli; sys.exit(cli.main(['speak', sys.argv[1], '--text-file', '-', "
            "'--out', sys.argv[2]]))")
    proc = subprocess.run([sys.executable, "-c", code, str(face_file), str(tmp_path / "x.wav")],
                          input=b"a" * (400_001 + 8), capture_output=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert b"far too large" in proc.stderr and proc.stderr.count(b"\n") == 1


HUGE_4001 = "1" * 4001
HUGE_5001 = "1" * 5001


@pytest.mark.parametrize("text, message", [
    (f'{{"a": {HUGE_4001}}}', "out of range"),
    (f'{{"a": {HUGE_5001}}}', "out of range"),
    ('{"a": 1e400}', "out of range"),
    ('{"a": NaN}', "non-finite"),
    ('{"a": 1, "a": 2}', "appears twice"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('{"a": "\\ud800"}', "lone surrogate"),
    ('{"\\udfff": 1}', "lone surrogate"),
])
def test_json_is_parsed_strictly(text, message):
    with pytest.raises(DataFileError, match=message):
        load_json(text, "x.json")


def _fdp_doc(random_sets, **generator):
    return fdp_document(random_sets[0], generator or None)


@pytest.mark.parametrize("generator, message", [
    ({"name": "random"}, "needs 'seed'"),
    ({"name": "random", "seed": 1, "index": 0}, "needs 'sigma'"),
    ({"name": "random", "seed": 1, "index": 0, "sigma": "3"}, "'sigma' of a random face must be a number"),
    ({"name": "caricature", "factor": 1.5, "mode": "difference", "source": 5}, "'source' of a caricature"),
    ({"name": "caricature", "factor": 1.5, "mode": "difference",
      "source": {"name": "x", "generator": {"name": "random"}}}, "source: a random face's provenance"),
    ({"name": "identikit", "requests": {"values": {"a": "b"}}, "source": "s", "unmet": []}, "'requests'"),
    ({"name": "photo", "photo": "p.jpg", "landmarks": "file", "nme": 0.1, "yaw_pitch_roll_deg": [1, 2]},
     "three numbers"),
    ({"name": 5}, "'name' must be text"),
    ({"name": "mine", "note": "\ud800"}, "lone surrogate"),
])
def test_fdp_provenance_is_checked_on_reading(random_sets, generator, message):
    doc = fdp_document(random_sets[0])
    doc["generator"] = generator
    text = json.dumps(doc)  # ensure_ascii: the surrogate travels as \\ud800
    with pytest.raises(DataFileError, match=message):
        parse_fdp_text(text, "f.fdp.json")


def test_fdp_of_any_other_generator_is_kept(random_sets):
    doc = fdp_document(random_sets[0])
    doc["generator"] = {"name": "my-tool", "settings": {"x": [1, 2]}}
    assert parse_fdp_text(json.dumps(doc)).generator == {"name": "my-tool", "settings": {"x": [1, 2]}}


def test_a_surrogate_in_an_fdp_file_fails_before_calibration(capsys, tmp_path, random_sets):
    doc = fdp_document(random_sets[0])
    doc["generator"] = {"name": "mine", "comment": "\ud800"}
    (tmp_path / "s.fdp.json").write_text(json.dumps(doc))
    code, _, err = run_cli(capsys, "calibrate", tmp_path / "s.fdp.json", "--out", tmp_path / "o")
    one_line_error(code, err, "lone surrogate")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("body, message", [
    (f'{{"format": "face-studio-landmarks", "format_version": 1, "points": [[{HUGE_4001}, 1]]}}', "out of range"),
    ('{"version": 2, "groups": {"a": {"landmarks": 5}}}', "'points' must be a list"),
    ('{"version": 2, "groups": {"a": 5}}', "'points' must be a list"),
    ('{"version": 2, "groups": []}', "'points' must be a list"),
])
def test_landmark_json_errors(tmp_path, body, message):
    from studio.formats.landmark_file import read_landmarks

    path = tmp_path / "l.json"
    path.write_text(body)
    with pytest.raises(StudioError, match=message):
        read_landmarks(path)


@pytest.mark.parametrize("doc, message", [
    ('{"format": "face-studio-trajectory", "format_version": 1, "fps": 30, "points": ["2.1"], '
     f'"frames": [[[{HUGE_4001}, 0, 0]]]}}', "out of range"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('{"format": "face-studio-trajectory", "format_version": 1, "fps": 1e-300, "points": ["2.1"], '
     '"frames": [[[0, 0, 0]]]}', "fps must be a number from 1"),
])
def test_trajectory_errors(capsys, tmp_path, face_file, doc, message):
    path = tmp_path / "t.json"
    path.write_text(doc)
    code, _, err = run_cli(capsys, "animate", face_file, "--trajectory", path, "--out", tmp_path / "x.gif")
    one_line_error(code, err, message)
    assert not (tmp_path / "x.gif").exists()


@pytest.mark.parametrize("header, message", [
    ("2.1 x 1e-300 1", "fps must be 1 to 1000"),
    ("2.1 x 30 1000000", "frame count must be 0..108,000"),
    (f"2.1 x 30 {HUGE_4001}", "frame count must be"),
    (f"2.1 x 30 {HUGE_5001}", "whole number"),
])
@pytest.mark.parametrize("suffix", [".gif", ".glb"])
def test_fap_header_limits(capsys, tmp_path, face_file, header, message, suffix):
    path = tmp_path / "t.fap"
    path.write_text(header + "\n" + " ".join(["0"] * 68) + "\n0\n")
    code, _, err = run_cli(capsys, "animate", face_file, "--fap", path, "--out", tmp_path / f"x{suffix}")
    one_line_error(code, err, message)
    assert not (tmp_path / f"x{suffix}").exists()


def test_speak_text_that_is_not_utf8(capsys, tmp_path, face_file):
    # a command line's byte 0xe9 reaches Python as the surrogate U+DCE9
    code, _, err = run_cli(capsys, "speak", face_file, "caf\udce9", "--out", tmp_path / "x.wav")
    one_line_error(code, err, "not valid UTF-8", "byte 0xe9")
    code, _, err = run_cli(capsys, "speak", face_file, "a\ud800", "--out", tmp_path / "x.wav")
    one_line_error(code, err, "lone surrogate U+D800")


def test_speech_length_is_bounded_by_its_duration(studio, tmp_path, face_file):
    from studio.jobs.speak import write_speech

    with pytest.raises(StudioError, match="takes .* s to say; a clip holds at most 5 s"):
        write_speech(studio, face_file, "龍" * 40, [tmp_path / "x.wav"], max_seconds=5)
    assert list(tmp_path.iterdir()) == []


def test_crowd_count_limit_follows_from_memory(capsys, tmp_path):
    code, _, err = run_cli(capsys, "crowd", "--count", "10000000", "--out", tmp_path / "c")
    one_line_error(code, err, "2,000,000", "bytes of memory a face")


@pytest.mark.parametrize("size, message", [
    ((40000, 50), "at most 16,384 pixels"),
    ((200000, 32), "at most 16,384 pixels"),
    ((4000, 200), "a strip, not a photo"),
    ((20, 400), "too small"),
])
def test_photo_sizes_refused_from_the_header(tmp_path, size, message):
    """A 6 KB PNG of 2 megapixels with a side of 40,000 aborted the detector
    (SIGABRT) before: now it is refused from the header, in a fresh process."""
    path = tmp_path / "strip.png"
    Image.new("L", size).save(path, optimize=True)
    proc = subprocess.run([sys.executable, "-m", "studio.cli", "photo", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert message.encode() in proc.stderr and proc.stderr.count(b"\n") == 1, proc.stderr
    assert not (tmp_path / "o").exists()


def test_photo_dimension_check_reads_the_header_only(monkeypatch):
    from studio.photo.image import check_dimensions

    check_dimensions(4000, 3000)
    for w, h in ((16385, 2000), (31, 400), (9000, 1000)):
        with pytest.raises(StudioError):
            check_dimensions(w, h)


def test_demo_fap_still_reads():
    from studio.formats.fap_file import read_fap

    track = read_fap(data_root() / "gallery" / "demo_clip.fap")
    assert len(track) > 10 and np.isfinite(track.values).all()


@pytest.fixture
def full_disk(tmp_path):
    """A 300 kB filesystem (root only: skipped where a tmpfs cannot be mounted)."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(mnt)],
                                           capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True)


@pytest.mark.slow
@pytest.mark.parametrize("words", [
    ["crowd", "--count", "40", "--shard-size", "10", "--workers", "2"],
    ["random", "--count", "2", "--size", "64"],
])
def test_a_full_disk_is_one_line(full_disk, words):
    proc = subprocess.run([sys.executable, "-m", "studio.cli", *words, "--out", str(full_disk / "o")],
                          capture_output=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count(b"\n") == 1 and b"No space left on device" in proc.stderr, proc.stderr
    if words[0] == "random":
        assert os.listdir(full_disk) == []  # the run's files appear together or not at all


@pytest.mark.slow
def test_out_at_a_mount_root(tmp_path, face_file):
    """A mount point cannot be renamed ("Device or resource busy"): the studio
    writes into an existing --out, never renames it (root only: skipped where a
    tmpfs cannot be mounted)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mnt)],
                                           capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        for _ in range(2):  # and again: its own earlier output
            proc = subprocess.run([sys.executable, "-m", "studio.cli", "calibrate", str(face_file), "--formats", "ply",
                                   "--out", str(mnt)], capture_output=True, timeout=600)
            assert proc.returncode == 0, proc.stderr
        assert sorted(os.listdir(mnt)) == [".face-studio-output.json", "face.fdp.json", "face.ply"]
    finally:
        subprocess.run(["umount", str(mnt)], check=True)
