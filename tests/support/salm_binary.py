"""What the Python tests that run the `salm` binary share: the binary itself, built with cargo and
copied out of the (possibly shared) target directory, and the ONNX Runtime library for its models.
"""

import glob
import importlib.util
import json
import os
import shutil
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def salm_binary(into: Path) -> Path:
    """Builds `salm` (release, the profile scripts/serve and scripts/test build, so nothing new is
    compiled after them) and copies it to `into`, so another build in the same target directory
    cannot replace it while it runs; $SALM_BIN names an already built one instead."""
    if os.environ.get("SALM_BIN"):
        return Path(shutil.copy2(os.environ["SALM_BIN"], into / "salm"))
    build = subprocess.run(
        ["cargo", "build", "--release", "--bin", "salm", "--locked",
         "--message-format=json-render-diagnostics"],
        cwd=REPO, stdout=subprocess.PIPE, text=True, check=True,
    )
    built = None
    for line in build.stdout.splitlines():
        message = json.loads(line)
        target = message.get("target", {})
        if message.get("reason") == "compiler-artifact" and target.get("name") == "salm" and "bin" in target.get("kind", []):
            built = message["executable"]
    assert built, "cargo reported no `salm` executable"
    return Path(shutil.copy2(built, into / "salm"))


def ort_library():
    """ONNX Runtime for the server's models: ORT_DYLIB_PATH, else the onnxruntime wheel importable
    here (the CI venv has it). Without one the server runs the methods that need no model."""
    if os.environ.get("ORT_DYLIB_PATH"):
        return os.environ["ORT_DYLIB_PATH"]
    spec = importlib.util.find_spec("onnxruntime")
    if spec is None or not spec.submodule_search_locations:
        return None
    found = sorted(glob.glob(os.path.join(spec.submodule_search_locations[0], "capi", "libonnxruntime.so.*")))
    return found[0] if found else None
