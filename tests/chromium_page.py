"""Open a page in a real headless Chromium through the DevTools protocol (test helper).

Debian's ``chromium`` is started as root with ``--headless --no-sandbox`` and a fresh profile,
on a free debugging port (``--remote-debugging-port=0``: Chromium writes the port it chose into
``DevToolsActivePort`` in the profile directory). The page's console errors, uncaught exceptions
and log errors are collected until the load event (plus a short settle time), then every
``<img>``'s ``complete`` and ``naturalWidth`` are read by evaluating JavaScript in the page.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-port=0",
)


def chromium_path() -> str | None:
    """The Chromium executable, or ``None`` when it is not installed."""
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return None


@dataclass
class PageReport:
    """What the browser saw."""

    console_errors: list[str] = field(default_factory=list)
    images: list[dict[str, Any]] = field(default_factory=list)
    title: str = ""


def load_page(path: Path, *, timeout_s: float = 60.0, settle_s: float = 0.5) -> PageReport:
    """Load ``path`` in headless Chromium and report console errors and images."""
    import websocket

    executable = chromium_path()
    if executable is None:
        raise RuntimeError("chromium is not installed (apt-get install chromium)")
    profile = Path(tempfile.mkdtemp(prefix="applenbv-chromium-"))
    process = subprocess.Popen(
        [executable, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "about:blank"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        port = _debug_port(profile, process, timeout_s)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as resp:
            targets = json.loads(resp.read())
        page = next(t for t in targets if t.get("type") == "page")
        ws = websocket.create_connection(
            page["webSocketDebuggerUrl"], timeout=timeout_s, suppress_origin=True
        )
        try:
            return _drive(ws, path, timeout_s, settle_s)
        finally:
            ws.close()
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)
        shutil.rmtree(profile, ignore_errors=True)


def _debug_port(profile: Path, process: subprocess.Popen[bytes], timeout_s: float) -> int:
    marker = profile / "DevToolsActivePort"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"chromium exited with status {process.returncode}")
        if marker.is_file():
            lines = marker.read_text().splitlines()
            if lines and lines[0].isdigit():
                return int(lines[0])
        time.sleep(0.05)
    raise RuntimeError("chromium did not open its debugging port")


class _Session:
    def __init__(self, ws: Any, timeout_s: float = 60.0) -> None:
        self.ws = ws
        self.timeout_s = timeout_s
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        my_id = self.next_id
        self.ws.settimeout(self.timeout_s)
        self.ws.send(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == my_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                result: dict[str, Any] = message.get("result", {})
                return result
            if "method" in message:
                self.events.append(message)

    def pump(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        self.ws.settimeout(0.1)
        while time.monotonic() < deadline:
            try:
                message = json.loads(self.ws.recv())
            except Exception:  # timeout: nothing pending
                continue
            if "method" in message:
                self.events.append(message)

    def wait_for(self, method: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        self.ws.settimeout(timeout_s)
        while time.monotonic() < deadline:
            if any(e["method"] == method for e in self.events):
                return
            message = json.loads(self.ws.recv())
            if "method" in message:
                self.events.append(message)
        raise RuntimeError(f"no {method} within {timeout_s} s")


def _drive(ws: Any, path: Path, timeout_s: float, settle_s: float) -> PageReport:
    session = _Session(ws, timeout_s)
    for domain in ("Page", "Runtime", "Log"):
        session.call(f"{domain}.enable")
    session.events.clear()
    session.call("Page.navigate", url=path.resolve().as_uri())
    session.wait_for("Page.loadEventFired", timeout_s)
    session.pump(settle_s)
    report = PageReport()
    for event in session.events:
        method, params = event["method"], event.get("params", {})
        if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            args = " ".join(str(a.get("value", a.get("description", ""))) for a in params["args"])
            report.console_errors.append(f"console.{params['type']}: {args}")
        elif method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            report.console_errors.append(f"exception: {details.get('text', details)}")
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            report.console_errors.append(f"log: {entry.get('text')} {entry.get('url', '')}")
    script = (
        "JSON.stringify({title: document.title, images: Array.from(document.images).map("
        "i => ({alt: i.alt, complete: i.complete, naturalWidth: i.naturalWidth, "
        "naturalHeight: i.naturalHeight}))})"
    )
    result = session.call("Runtime.evaluate", expression=script, returnByValue=True)
    data = json.loads(result["result"]["value"])
    report.images = data["images"]
    report.title = data["title"]
    return report
