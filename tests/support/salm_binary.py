"""What the Python tests that run the `salm` binary share: the binary itself, built with cargo and
copied out of the (possibly shared) target directory, the ONNX Runtime library for its models, and
`salm serve` started and stopped.
"""

import glob
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# How long the server may take to print its address.
START_TIMEOUT_S = 60.0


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


def start_salm(binary, db, bind="127.0.0.1:0"):
    """`salm serve` on `bind` with its memory in `db`; returns the process and its base URL."""
    env = dict(os.environ)
    library = ort_library()
    if library:
        env["ORT_DYLIB_PATH"] = library
    process = subprocess.Popen(
        [str(binary), "serve", "--bind", bind, "--db", str(db), "--shutdown-drain-ms", "0"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    found = {}
    listening = threading.Event()

    def read_stdout():
        # Reads every line, so the server never blocks on a full pipe.
        for line in process.stdout:
            if line.startswith("salm listening on "):
                found["url"] = line.split()[3]
                listening.set()

    threading.Thread(target=read_stdout, daemon=True).start()
    if not listening.wait(START_TIMEOUT_S):
        stop_salm(process)
        raise RuntimeError("salm serve printed no address")
    return process, found["url"]


def stop_salm(process):
    """SIGTERM, the graceful shutdown; killed if it has not ended within 30 s."""
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
