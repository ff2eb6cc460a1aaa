"""Screenshot a recording in Rerun's web viewer, headless (Chromium + SwiftShader software GL).

    python tools/screenshot_rrd.py RECORDING.rrd OUT.png [--wait 25] [--time SECONDS]

Serves the file with ``rerun --serve-web``, opens the viewer in headless Chromium (Debian package
``chromium``) through the DevTools protocol, waits for it to load and play, and saves a PNG.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import signal
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import websockets

CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run", "--disable-quic", "--window-size=1600,900"]


def wait_for(url: str, seconds: float) -> str:
    end = time.time() + seconds
    while time.time() < end:
        try:
            return urllib.request.urlopen(url, timeout=2).read().decode()
        except OSError:
            time.sleep(0.5)
    raise TimeoutError(url)


async def capture(ws_url: str, page: str, wait: float, out: Path) -> None:
    async with websockets.connect(ws_url, max_size=2**26) as ws:
        async def call(i, method, **params):
            await ws.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("id") == i:
                    return msg.get("result", {})
        await call(1, "Page.enable")
        await call(2, "Emulation.setDeviceMetricsOverride", width=1600, height=900, deviceScaleFactor=1, mobile=False)
        await call(3, "Page.navigate", url=page)
        await asyncio.sleep(wait)
        shot = await call(4, "Page.captureScreenshot", format="png")
        out.write_bytes(base64.b64decode(shot["data"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd")
    parser.add_argument("out")
    parser.add_argument("--wait", type=float, default=25.0, help="seconds to let the viewer load")
    args = parser.parse_args()
    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    chromium = shutil.which("chromium") or sys.exit("needs Debian's chromium: apt-get install chromium")
    # own process group: the ``rerun`` entry point runs the real server as a child
    server = subprocess.Popen([rerun, "--serve-web", "--web-viewer-port", "9190", "--port", "9877", args.rrd],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        browser = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                    "--remote-debugging-port=9222", "about:blank"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_for("http://127.0.0.1:9190", 30)
            targets = json.loads(wait_for("http://127.0.0.1:9222/json", 30))
            ws_url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
            page = "http://127.0.0.1:9190/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9877%2Fproxy"
            asyncio.run(capture(ws_url, page, args.wait, Path(args.out)))
        finally:
            browser.terminate()
            browser.wait(timeout=10)
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(timeout=10)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
