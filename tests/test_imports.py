"""A command imports only what it uses: ``random`` never loads the photo
detector, the app's server, the crowd's cluster or the test browser."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NEVER_ON_RANDOM = ("mediapipe", "streamlit", "dask", "distributed", "playwright", "cv2", "pyarrow", "matplotlib")


def _modules_after(words: list[str], tmp_path: Path) -> set[str]:
    code = ("import json, sys; from studio import cli; code = cli.main(sys.argv[1:]); "
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules}))); sys.exit(code)")
    proc = subprocess.run([sys.executable, "-c", code, *words], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def test_random_imports_only_what_it_uses(tmp_path):
    loaded = _modules_after(["random", "--count", "1", "--formats", "fdp", "--out", str(tmp_path / "r")], tmp_path)
    assert "studio" in loaded and "numpy" in loaded
    assert not loaded & set(NEVER_ON_RANDOM), sorted(loaded & set(NEVER_ON_RANDOM))


def test_help_imports_no_engine(tmp_path):
    loaded = _modules_after(["info", "--help"], tmp_path)
    assert not loaded & {"scipy", "trimesh", "pyrender", "PIL", *NEVER_ON_RANDOM}
