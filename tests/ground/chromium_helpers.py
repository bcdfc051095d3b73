"""A real headless Chromium, driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``).

Chromium reads commands on its fd 3 and writes answers on fd 4, JSON messages ending in a NUL
byte: the standard library is enough, no websocket client. The page runs in real time (no
virtual time budget), so what it shows after N seconds is what a user would see.
"""
import json
import os
import select
import shutil
import subprocess
import time

import pytest

NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


def find_chromium():
    """The browser's path: $CHROMIUM, or the first of NAMES on PATH; the test skips, saying how
    to install it, only when there is none (CI installs Debian's chromium)."""
    path = os.environ.get("CHROMIUM") or next((p for p in map(shutil.which, NAMES) if p), None)
    if not path:
        pytest.skip("no Chromium on this machine (apt-get install chromium; .ci/run installs it)")
    return path


class Chromium:
    """One headless browser with one page at ``url``; :meth:`evaluate` runs JavaScript in it."""

    def __init__(self, url, profile_dir, width=1200, height=560):
        to_browser_r, self._w = os.pipe()
        self._r, from_browser_w = os.pipe()

        def fds():  # in the child: the protocol's fds 3 and 4, kept open across exec
            a, b = os.dup(to_browser_r), os.dup(from_browser_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [find_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--disable-extensions", "--remote-debugging-pipe", "--user-data-dir=%s" % profile_dir,
             "--window-size=%d,%d" % (width, height), "about:blank"],
            preexec_fn=fds, close_fds=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._buf, self._id = b"", 0
        target = self.call("Target.createTarget", url=url)["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        deadline = time.monotonic() + 30.0
        while not self.evaluate("location.href !== 'about:blank' && document.readyState === 'complete'"):
            if time.monotonic() > deadline:
                raise TimeoutError("%s did not load within 30 s" % url)
            time.sleep(0.1)

    def call(self, method, session=None, timeout=20.0, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError("%s: %s" % (method, reply["error"]))
                    return reply["result"]
            if select.select([self._r], [], [], 0.2)[0]:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise RuntimeError("Chromium closed its DevTools pipe (exit %s)" % self.proc.poll())
                self._buf += chunk
        raise TimeoutError("no answer to %s within %.0f s" % (method, timeout))

    def evaluate(self, expression):
        """The value of ``expression`` in the page (JSON-able; a Promise is awaited)."""
        out = self.call("Runtime.evaluate", session=self.session, expression=expression, returnByValue=True,
                        awaitPromise=True)
        if "exceptionDetails" in out:
            raise RuntimeError("page: %s" % out["exceptionDetails"])
        return out["result"].get("value")

    def screenshot(self, path):
        import base64

        data = self.call("Page.captureScreenshot", session=self.session, format="png")["data"]
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))

    def close(self):
        try:
            self.call("Browser.close", timeout=5.0)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._w)
        os.close(self._r)
