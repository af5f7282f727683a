#!/usr/bin/env python3
"""The label page in headless Firefox, driven over WebDriver BiDi (Firefox's own remote
protocol; it no longer speaks the DevTools protocol the Chromium test uses).

It serves a site with `reefscout label`, opens the page, picks an image (checking that it
and its thumbnail loaded, whatever the site's image format: Firefox shows no TIFF itself),
clicks three patches and drags over three more with real pointer input, waits for the
overlay, presses `s`, and checks that the saved clicks file holds exactly those patches,
with the thresholds and the image's file, and that the overlay changed at each of them. On a
site without ground truth it checks that the page shows no ground-truth panel. Then `u`
undoes the drag and the right arrow opens the next image. Exits non-zero, with the reason,
on any failure.

    tools/firefox_check.py --reefscout target/debug/reefscout --site DIR [--shot page.png]

Needs `firefox-esr` (Debian) and the `websockets` module (PyPI); tools/setup.sh installs both.
"""

import argparse
import asyncio
import base64
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import websockets

FIREFOX = shutil.which("firefox-esr") or shutil.which("firefox")


class Bidi:
    """A minimal WebDriver BiDi client: one command at a time, events ignored."""

    def __init__(self, ws):
        self.ws = ws
        self.next_id = 0

    async def call(self, method, params):
        self.next_id += 1
        await self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.recv())
            if msg.get("id") != self.next_id:
                continue
            if msg.get("type") == "error":
                raise RuntimeError(f"{method}: {msg.get('error')}: {msg.get('message')}")
            return msg["result"]


async def evaluate(bidi, ctx, js):
    r = await bidi.call(
        "script.evaluate",
        {
            "expression": f"JSON.stringify(({js}))",
            "target": {"context": ctx},
            "awaitPromise": True,
        },
    )
    if r.get("type") == "exception":
        raise RuntimeError(f"evaluate {js}: {r['exceptionDetails'].get('text')}")
    value = r["result"].get("value")
    return None if value in (None, "undefined") else json.loads(value)


async def wait_for(bidi, ctx, js, timeout=30.0):
    start = time.monotonic()
    while not await evaluate(bidi, ctx, f"!!({js})"):
        if time.monotonic() - start > timeout:
            status = await evaluate(bidi, ctx, "document.getElementById('status').textContent")
            raise RuntimeError(f"timed out waiting for {js}; status: {status}")
        await asyncio.sleep(0.05)


def pointer(actions):
    return {"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": actions}


async def perform(bidi, ctx, source):
    await bidi.call("input.performActions", {"context": ctx, "actions": [source]})


async def press(bidi, ctx, key):
    await perform(
        bidi,
        ctx,
        {"type": "key", "id": "keyboard", "actions": [{"type": "keyDown", "value": key}, {"type": "keyUp", "value": key}]},
    )


OVERLAY_PIXELS = """(() => { const c = document.getElementById('overlay'); const g = c.getContext('2d');
  const n = label.site.grid_side; return %s.map(p => Array.from(g.getImageData(
  Math.floor(((p %% n) + 0.5) * c.width / n), Math.floor((Math.floor(p / n) + 0.5) * c.height / n),
  1, 1).data)); })()"""


async def drive(url, site_dir, shot):
    profile = tempfile.mkdtemp(prefix="reefscout-firefox-")
    proc = subprocess.Popen(
        [FIREFOX, "--headless", "--no-remote", "--profile", profile, "--remote-debugging-port", "0",
         "--width", "1280", "--height", "860"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ws_url = None
        deadline = time.monotonic() + 60
        while ws_url is None:
            line = proc.stderr.readline()
            if not line and (proc.poll() is not None or time.monotonic() > deadline):
                raise RuntimeError("Firefox exited or never announced its WebDriver BiDi port")
            m = re.search(r"WebDriver BiDi listening on (ws://\S+)", line)
            if m:
                ws_url = m.group(1).rstrip("/") + "/session"
        async with websockets.connect(ws_url, max_size=64 << 20) as ws:
            bidi = Bidi(ws)
            await bidi.call("session.new", {"capabilities": {}})
            ctx = (await bidi.call("browsingContext.getTree", {}))["contexts"][0]["context"]
            await bidi.call("browsingContext.setViewport", {"context": ctx, "viewport": {"width": 1280, "height": 860}})
            await bidi.call("browsingContext.navigate", {"context": ctx, "url": url, "wait": "complete"})
            await wait_for(bidi, ctx, "window.label && window.label.ready")
            info = await evaluate(bidi, ctx, "label.site")
            species = await evaluate(bidi, ctx, "label.species")
            n = info["grid_side"]
            image = min(1, len(info["images"]) - 1)
            await evaluate(bidi, ctx, f"document.querySelector('#thumbs li[data-index=\"{image}\"]').click()")
            await wait_for(bidi, ctx, f"label.image === {image} && label.imageLoaded")
            if not await evaluate(bidi, ctx, "document.getElementById('photo').naturalWidth > 0"):
                raise RuntimeError(f"image {info['images'][image]} did not load")
            thumb = f"document.querySelector('#thumbs li[data-index=\"{image}\"] img')"
            await wait_for(bidi, ctx, f"{thumb}.complete && {thumb}.naturalWidth > 0")
            panels = await evaluate(bidi, ctx, "document.getElementById('sitemap').layout.panels")
            if panels != (3 if info["gt"] else 2):
                raise RuntimeError(f"the site map has {panels} panels; ground truth: {info['gt'] is not None}")
            clicks = [n + 1, 2 * n + n // 2, (n - 2) * n + n - 2]
            row = n // 2 + 2
            drag = [row * n + 1, row * n + 2, row * n + 3]
            expected = clicks + drag
            before = await evaluate(bidi, ctx, OVERLAY_PIXELS % json.dumps(expected))
            left, top, width, height = await evaluate(
                bidi, ctx,
                "(() => { const r = document.getElementById('overlay').getBoundingClientRect(); "
                "return [r.left, r.top, r.width, r.height]; })()")

            def at(p):
                return {"x": int(left + (p % n + 0.5) * width / n), "y": int(top + (p // n + 0.5) * height / n)}

            for p in clicks:
                await perform(bidi, ctx, pointer([
                    {"type": "pointerMove", **at(p)},
                    {"type": "pointerDown", "button": 0},
                    {"type": "pointerUp", "button": 0},
                ]))
            steps = [{"type": "pointerMove", **at(drag[0])}, {"type": "pointerDown", "button": 0}]
            steps += [{"type": "pointerMove", "duration": 50, **at(p)} for p in drag[1:]]
            steps.append({"type": "pointerUp", "button": 0})
            await perform(bidi, ctx, pointer(steps))
            selection = await evaluate(bidi, ctx, "label.selection")
            if selection != expected:
                raise RuntimeError(f"the page's selection is {selection}, expected {expected}")
            await wait_for(bidi, ctx, "label.overlayVersion === label.editVersion && label.mapVersion === label.editVersion")
            after = await evaluate(bidi, ctx, OVERLAY_PIXELS % json.dumps(expected))
            for p, b, a in zip(expected, before, after):
                if a == b or a[3] == 0:
                    raise RuntimeError(f"the overlay did not change at patch {p}: {b} -> {a}")
            await press(bidi, ctx, "s")
            await wait_for(bidi, ctx, "label.saved !== null")
            saved = os.path.join(site_dir, "clicks", f"{species}.json")
            with open(saved) as f:
                doc = json.load(f)
            sigma = await evaluate(bidi, ctx, "label.sigma")
            if (doc["image"] != info["images"][image] or doc["patches"] != expected
                    or doc.get("sigma") != sigma or not doc.get("file", "").endswith(info["images"][image])):
                raise RuntimeError(f"{saved} holds {doc}, expected image {info['images'][image]} patches {expected} sigma {sigma}")
            if shot:
                png = (await bidi.call("browsingContext.captureScreenshot", {"context": ctx}))["data"]
                with open(shot, "wb") as f:
                    f.write(base64.b64decode(png))
            await press(bidi, ctx, "u")
            if await evaluate(bidi, ctx, "label.selection") != clicks:
                raise RuntimeError("undo did not remove the drag")
            await press(bidi, ctx, "\uE014")  # ArrowRight
            await wait_for(bidi, ctx, f"label.image === {image + 1}")
            version = await bidi.call("session.status", {})
            truth = "with" if info["gt"] else "without"
            print(f"firefox check: ok ({os.path.basename(FIREFOX)}; site {truth} ground truth; saved {saved} with {len(expected)} patches; {version.get('message', '')})")
            try:
                await bidi.call("browser.close", {})
            except Exception:
                pass
    finally:
        proc.kill()
        proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reefscout", required=True, help="the reefscout binary")
    ap.add_argument("--site", required=True, help="a site directory with its embedding store")
    ap.add_argument("--shot", help="write a PNG screenshot here")
    args = ap.parse_args()
    if FIREFOX is None:
        sys.exit("firefox check: no firefox-esr or firefox on PATH (tools/setup.sh installs firefox-esr)")
    server = subprocess.Popen(
        [args.reefscout, "label", "--site", args.site, "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = server.stdout.readline()
        m = re.search(r"(http://\S+/)", line)
        if not m:
            sys.exit(f"firefox check: reefscout label did not start: {line}{server.stderr.read()}")
        asyncio.run(drive(m.group(1), args.site, args.shot))
    except RuntimeError as e:
        sys.exit(f"firefox check: {e}")
    finally:
        server.terminate()
        server.wait()


if __name__ == "__main__":
    main()
