"""Browser test of the clinic web page in a real headless Chromium (Debian's chromium and
chromedriver), driven over chromedriver's W3C WebDriver HTTP API with the standard library
only (nothing to install beyond the two Debian packages and pytest).

It starts `dyad up` on a fresh data directory (DYAD_BIN, default target/debug/dyad), issues a
clinician token with `dyad token create`, then, in the page only: enters the token, enrols a
participant, starts a short demo block, watches the live progress until the session finishes
and opens its report. The report is checked in the page and saved as a screenshot to
DYAD_SCREENSHOT (default: a temporary file; the committed one is docs/img/report-session.png).

    DYAD_BIN=target/debug/dyad python3 -m pytest -q -p no:cacheprovider tests/browser
"""

import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.request

import pytest

DYAD = os.environ.get("DYAD_BIN", "target/debug/dyad")
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("CHROMEDRIVER", "/usr/bin/chromedriver")
# The W3C WebDriver id of an element in a reply.
ELEMENT = "element-6066-11e4-a52e-4f735466cecf"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(what, check, timeout):
    """Polls `check` until it returns a true value; fails naming `what` after `timeout` s."""
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        try:
            v = check()
            if v:
                return v
        except WebDriverError as e:  # e.g. an element not there yet
            last = e
        time.sleep(0.2)
    pytest.fail(f"timed out after {timeout} s waiting for {what} (last: {last})")


class WebDriverError(Exception):
    pass


class Browser:
    """The few WebDriver commands the test needs, over HTTP to chromedriver."""

    def __init__(self, url):
        self.url = url
        self.sid = None

    def call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(
            self.url + path, data=data, method=method,
            headers={"content-type": "application/json"},
        )
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return json.load(r)["value"]
        except urllib.error.HTTPError as e:
            raise WebDriverError(f"{method} {path}: {e.code} {e.read().decode()[:400]}") from None

    def start(self, profile):
        caps = {
            "capabilities": {
                "alwaysMatch": {
                    "browserName": "chrome",
                    "goog:chromeOptions": {
                        "binary": CHROMIUM,
                        "args": [
                            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                            "--no-first-run", "--disable-background-networking",
                            "--disable-component-update", "--disable-sync",
                            "--disable-dev-shm-usage", f"--user-data-dir={profile}",
                            "--window-size=1280,1900",
                        ],
                    },
                }
            }
        }
        self.sid = self.call("POST", "/session", caps)["sessionId"]

    def s(self, path):
        return f"/session/{self.sid}{path}"

    def go(self, url):
        self.call("POST", self.s("/url"), {"url": url})

    def find(self, css):
        return self.call("POST", self.s("/element"), {"using": "css selector", "value": css})[ELEMENT]

    def type(self, css, text):
        el = self.find(css)
        self.call("POST", self.s(f"/element/{el}/clear"), {})
        self.call("POST", self.s(f"/element/{el}/value"), {"text": text})

    def click(self, css):
        self.call("POST", self.s(f"/element/{self.find(css)}/click"), {})

    def js(self, script, *args):
        return self.call("POST", self.s("/execute/sync"), {"script": script, "args": list(args)})

    def text(self, css):
        return self.js("const e = document.querySelector(arguments[0]); return e ? e.textContent : null;", css)

    def screenshot(self, css):
        return base64.b64decode(self.call("GET", self.s(f"/element/{self.find(css)}/screenshot")))

    def quit(self):
        if self.sid:
            try:
                self.call("DELETE", self.s(""))
            except (WebDriverError, OSError):
                pass


@pytest.fixture(scope="module")
def platform():
    """`dyad up` on a fresh data directory: (page URL, data dir)."""
    work = tempfile.mkdtemp(prefix="dyad-browser-")
    data = os.path.join(work, "data")
    addr_file = os.path.join(work, "addrs.json")
    log = open(os.path.join(work, "up.log"), "w+")
    up = subprocess.Popen(
        [DYAD, "up", "--data-dir", data, "--addr-file", addr_file],
        stdout=log, stderr=subprocess.STDOUT,
    )
    try:
        def ready():
            if up.poll() is not None:
                log.seek(0)
                pytest.fail(f"dyad up exited early: {log.read()}")
            return os.path.exists(addr_file) and os.path.getsize(addr_file) > 0
        wait_for("dyad up's address file", ready, 60)
        with open(addr_file) as f:
            addrs = json.load(f)
        assert "gateway_http" in addrs, addrs
        log.seek(0)
        out = log.read()
        url = f"http://{addrs['gateway_http']}/"
        assert url in out, f"dyad up should say the page's URL {url}:\n{out}"
        yield url, data
    finally:
        up.send_signal(signal.SIGINT)
        try:
            up.wait(timeout=30)
        except subprocess.TimeoutExpired:
            up.kill()
            up.wait()
        log.close()
        shutil.rmtree(work, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    if not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)):
        pytest.fail(f"needs Debian's chromium and chromedriver ({CHROMIUM}, {CHROMEDRIVER})")
    port = free_port()
    profile = tempfile.mkdtemp(prefix="dyad-chromium-")
    driver = subprocess.Popen(
        [CHROMEDRIVER, f"--port={port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    b = Browser(f"http://127.0.0.1:{port}")
    try:
        def status():
            try:
                return b.call("GET", "/status").get("ready")
            except OSError:
                return False
        wait_for("chromedriver", status, 30)
        b.start(profile)
        yield b
    finally:
        b.quit()
        driver.terminate()
        try:
            driver.wait(timeout=10)
        except subprocess.TimeoutExpired:
            driver.kill()
        shutil.rmtree(profile, ignore_errors=True)


def clinician_token(data):
    out = subprocess.run(
        [DYAD, "token", "create", "--data-dir", data, "--role", "clinician", "--name", "browser"],
        check=True, capture_output=True, text=True,
    )
    tok = out.stdout.strip()
    assert tok.startswith("dyad_"), out
    return tok


def test_a_clinician_runs_a_session_and_reads_its_report_in_the_page(platform, browser):
    url, data = platform
    b = browser
    b.go(url)
    assert b.js("return document.title") == "Dyad clinic"
    # Without a token the page says so and the API refuses it.
    wait_for("the no-token notice", lambda: "UNAUTHENTICATED" in (b.text("#status") or ""), 20)

    b.type("#token", clinician_token(data))
    b.click("#token-form button[type=submit]")
    wait_for("sign-in", lambda: b.text("#status") == "Signed in with a token.", 20)
    protocols = b.js("return [...document.querySelectorAll('#protocol option')].map(o => o.value)")
    assert {"able-bodied-validation", "stroke-assessment", ""} <= set(protocols), protocols

    # Enrol through the form.
    b.click("#enrol-details summary")
    b.type("#enrol-form input[name=participant_id]", "P-browser-1")
    b.type("#enrol-form input[name=code]", "B01")
    b.click("#enrol-form button[type=submit]")
    wait_for("enrolment", lambda: "enrolled" in (b.text("#status") or ""), 30)

    # A short demo block: the 4 resonances, 1 repetition.
    assert b.js("return document.querySelector('#start-participant').value") == "P-browser-1"
    b.js("document.querySelector('#protocol').value = ''")
    b.type("#start-form input[name=repetitions]", "1")
    b.type("#start-form input[name=session_id]", "S-browser-1")
    b.click("#start")
    wait_for("the live view", lambda: b.text("#live-id") == "S-browser-1", 30)

    # Progress events arrive over the live stream (one log line each), then it finishes.
    wait_for("the session to finish", lambda: b.text("#live-state") == "finished", 240)
    done, total = b.text("#live-count").removesuffix(" trials").split(" / ")
    assert done == total and int(total) >= 4, b.text("#live-count")
    assert b.js("const p = document.querySelector('#live-progress'); return [p.value, p.max]") == [
        int(total), int(total)]
    log = b.js("return [...document.querySelectorAll('#live-log li')].map(l => l.textContent)")
    stored = [line for line in log if line.startswith("trial ") and " stored: " in line]
    assert len(stored) == int(total), log
    assert any(line.startswith(f"session finished: {total} of {total}") for line in log), log

    # Open the report in the page.
    b.click("#open-report")
    wait_for("the report", lambda: b.js(
        "const f = document.querySelector('#report');"
        "return !document.querySelector('#report-section').hidden && f.contentDocument &&"
        " f.contentDocument.readyState === 'complete' &&"
        " f.contentDocument.body && f.contentDocument.body.innerText.length > 0;"), 30)
    report = b.js("return document.querySelector('#report').contentDocument.body.innerText")
    assert "Session report S-browser-1" in report, report[:500]
    assert "B01" in report, report[:500]
    svgs = b.js("return document.querySelector('#report').contentDocument.querySelectorAll('svg').length")
    assert svgs >= 1, svgs
    # The sessions table lists it as finished.
    rows = b.js("return [...document.querySelectorAll('#sessions tbody tr')].map(r => r.dataset.session)")
    assert "S-browser-1" in rows, rows

    png = b.screenshot("#report-section")
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000, len(png)
    out = os.environ.get("DYAD_SCREENSHOT") or os.path.join(tempfile.gettempdir(), "report-session.png")
    with open(out, "wb") as f:
        f.write(png)
