"""The console in a real browser: `salm demo` on 127.0.0.1, its console page in headless Chromium,
driven over the DevTools protocol.

The test starts the `salm demo` binary (built with cargo, copied out of the shared target
directory) with a fresh SQLite file, opens the console address it prints (the episode's id and
token in the fragment) in headless Chromium, and checks what the page actually drew, read back
from the SVG elements (`window.salmConsole.drawn`): the scene draws and the robot's drawn position
changes between two frames; a sentence typed into the chat box and sent with Enter shows the
"understood" reply and the guidance panel's new value; the social-distance ring's drawn radius
grows after "keep at least 1.5 m from people"; "Replay from memory" draws the stored steps again.
It prints the page weight and the time to the
first drawn step (performance timing, not asserted), and saves a screenshot under
target/console-test/ (or $SALM_CONSOLE_OUT). Needs `chromium` (CI installs Debian's) and
websockets; skipped only where chromium is not installed.
"""

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from base64 import b64decode
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("chromium is not installed", allow_module_level=True)

from websockets.sync.client import connect  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "support"))
from salm_binary import ort_library, salm_binary  # noqa: E402

OUT = Path(os.environ.get("SALM_CONSOLE_OUT", REPO / "target" / "console-test"))
# How long the demo may take to print its console address, and Chromium its DevTools port.
START_TIMEOUT_S = 60.0
# How long the page may take to show what a check waits for.
WAIT_S = 20.0
SENTENCE = "keep at least 1.5 m from people"
PAGE_BUDGET_BYTES = 300 * 1024


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """`salm demo` on 127.0.0.1 with a fresh SQLite file; yields (base URL, console URL)."""
    tmp = tmp_path_factory.mktemp("demo")
    env = dict(os.environ)
    library = ort_library()
    if library:
        env["ORT_DYLIB_PATH"] = library
    process = subprocess.Popen(
        [str(salm_binary(tmp)), "demo", "--bind", "127.0.0.1:0", "--db", str(tmp / "salm.db"),
         "--shutdown-drain-ms", "0", "--seed", "3"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    found = {}
    ready = threading.Event()

    def read_stdout():
        # Reads every line, so the demo never blocks on a full pipe.
        for line in process.stdout:
            if line.startswith("salm listening on "):
                found["base"] = line.split()[3]
            if line.startswith("console: ") and "console" not in found:
                found["console"] = line.split()[1]
                ready.set()

    threading.Thread(target=read_stdout, daemon=True).start()
    try:
        assert ready.wait(START_TIMEOUT_S), "salm demo printed no console address"
        yield found["base"], found["console"]
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


class DevTools:
    """A minimal Chrome DevTools Protocol client over one page's WebSocket."""

    def __init__(self, ws):
        self.ws = ws
        self.ids = itertools.count(1)

    def call(self, method, **params):
        id_ = next(self.ids)
        self.ws.send(json.dumps({"id": id_, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv(timeout=WAIT_S))
            if message.get("id") == id_:
                assert "error" not in message, f"{method}: {message['error']}"
                return message["result"]

    def eval(self, expression):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        assert "exceptionDetails" not in result, f"{expression}: {result['exceptionDetails']}"
        return result["result"].get("value")

    def wait_for(self, expression, what):
        """The value of `expression` once it is truthy, polled; fails after WAIT_S naming `what`."""
        deadline = time.monotonic() + WAIT_S
        while True:
            value = self.eval(expression)
            if value:
                return value
            assert time.monotonic() < deadline, f"the page never showed {what} (last: {value!r})"
            time.sleep(0.05)

    def key(self, key, code, keycode, text=""):
        for kind in ("keyDown", "keyUp"):
            self.call("Input.dispatchKeyEvent", type=kind, key=key, code=code,
                      windowsVirtualKeyCode=keycode, nativeVirtualKeyCode=keycode,
                      text=text if kind == "keyDown" else "")


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium with DevTools on a free port; yields a DevTools client of its page."""
    profile = Path(tempfile.mkdtemp(prefix="salm-chromium-"))
    process = subprocess.Popen(
        [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
         "--no-first-run", "--no-default-browser-check", "--remote-debugging-port=0",
         f"--user-data-dir={profile}", "--window-size=1400,1150", "--hide-scrollbars", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (port_file.exists() and port_file.read_text().count("\n") >= 1):
            assert process.poll() is None, "chromium exited at start"
            assert time.monotonic() < deadline, "chromium opened no DevTools port"
            time.sleep(0.1)
        port = port_file.read_text().splitlines()[0]
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list"))
        page = next(t for t in targets if t["type"] == "page")
        with connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=START_TIMEOUT_S) as ws:
            devtools = DevTools(ws)
            devtools.call("Page.enable")
            devtools.call("Runtime.enable")
            yield devtools
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        shutil.rmtree(profile, ignore_errors=True)


def drawn(devtools):
    return devtools.eval("window.salmConsole && window.salmConsole.drawn")


def test_the_console_draws_the_demo_live_and_the_chat_box_steers_it(demo, browser):
    base, console = demo
    weight = sum(
        len(urllib.request.urlopen(base + path).read())
        for path in ("/console", "/console/console.js", "/console/console.css")
    )
    print(f"console page weight: {weight} bytes ({weight / 1024:.1f} KiB)")
    assert weight < PAGE_BUDGET_BYTES

    browser.call("Page.navigate", url=console)
    browser.wait_for("document.readyState === 'complete'", "a loaded page")
    first = browser.wait_for("window.salmConsole && window.salmConsole.drawn", "a drawn step")
    timing = browser.eval(
        "(() => { const n = performance.getEntriesByType('navigation')[0];"
        " return {first_draw_ms: window.salmConsole.firstDrawMs, dom_content_loaded_ms: n.domContentLoadedEventEnd,"
        " load_ms: n.loadEventEnd}; })()"
    )
    print(f"console timing on 127.0.0.1 (ms after navigation start): {timing}")

    # The scene: the robot, the people (the user among them when there is one), the goal, the ring.
    assert first["humans"] > 0 and first["goal_drawn"], first
    assert first["ring_r"] > first["robot"]["r"], first
    labelled = browser.eval("[...document.querySelectorAll('input')].every((i) => i.labels.length > 0)")
    assert labelled, "every input has a label a screen reader reads"
    later = browser.wait_for(
        f"(() => {{ const d = window.salmConsole.drawn; return d.frame > {first['frame']} &&"
        f" (d.robot.x !== {first['robot']['x']} || d.robot.y !== {first['robot']['y']}) && d; }})()",
        "the robot drawn somewhere else in a later frame",
    )
    assert later["seq"] > first["seq"], (first, later)
    ring_before = later["ring_r"]
    version_before = int(browser.eval("document.getElementById('guidance-version').dataset.version"))

    # Typed into the chat box, sent with Enter.
    browser.eval("document.getElementById('chat-input').focus()")
    browser.call("Input.insertText", text=SENTENCE)
    browser.key("Enter", "Enter", 13, "\r")
    understood = browser.wait_for(
        "(() => { const r = document.querySelector('#chat-log li.robot'); return r && r.dataset.understood; })()",
        "the understood reply in the chat log",
    )
    print(f"understood: {understood}")
    assert "1.5" in understood, understood
    panel = browser.wait_for(
        "(() => { const c = document.getElementById('g-social_distance_m');"
        " return c.dataset.value === '1.5' && c.textContent; })()",
        "the guidance panel's new social distance",
    )
    assert panel == "1.50 m", panel
    version = int(browser.eval("document.getElementById('guidance-version').dataset.version"))
    assert version == version_before + 1
    changed = browser.eval("document.querySelector('tr[data-field=social_distance_m]').classList.contains('changed')")
    assert changed, "the changed field is marked"

    grown = browser.wait_for(
        f"(() => {{ const d = window.salmConsole.drawn; return d.guidance_version >= {version} && d.ring_r > {ring_before} && d; }})()",
        "a larger social-distance ring",
    )
    assert abs(grown["ring_r"] - (grown["robot"]["r"] + 1.5)) < 1e-3, grown
    print(f"ring radius: {ring_before} m -> {grown['ring_r']} m")
    browser.wait_for(
        "[...document.querySelectorAll('#timeline li')].some((li) => li.textContent.includes('keep at least 1.5 m'))",
        "the sentence in the timeline",
    )

    # A few more steps under the new guidance, then the screenshot.
    browser.wait_for(f"window.salmConsole.drawn.seq >= {grown['seq'] + 8}", "steps under the new guidance")
    # The whole page in one picture: the viewport as tall as the page.
    browser.eval("window.scrollTo(0, 0)")
    height = browser.eval("document.documentElement.scrollHeight")
    browser.call("Emulation.setDeviceMetricsOverride", width=1400, height=height, deviceScaleFactor=1, mobile=False)
    browser.wait_for(f"window.salmConsole.drawn.seq >= {grown['seq'] + 10}", "a step drawn at the new size")
    shot = browser.call("Page.captureScreenshot", format="png")
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "console.png"
    path.write_bytes(b64decode(shot["data"]))
    print(f"screenshot: {path}")

    # Replay from memory: the steps stored so far, drawn again from the start.
    live_seq = browser.eval("window.salmConsole.drawn.seq")
    browser.eval("document.getElementById('replay-button').click()")
    replayed = browser.wait_for(
        "(() => { const d = window.salmConsole.drawn; return d.replay && d.frame && d; })()", "a replayed step"
    )
    assert replayed["seq"] <= live_seq, (replayed, live_seq)
    browser.wait_for(
        f"window.salmConsole.drawn.replay && window.salmConsole.drawn.seq > {replayed['seq']}", "the replay moving on"
    )
