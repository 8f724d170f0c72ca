"""Screenshot of a replay in rerun's web viewer, rendered by headless Chromium (no GPU needed).

    python -m benchmark.replay.screenshot results/rrd/k20_MakeBreakfast_open_s0_i2.rrd docs/img/replay.png

Serves the recording (and the `smart-help-bench.rbl` layout next to it) with
`rerun --web-viewer`, loads the viewer in `chromium --headless` with WebGL on SwiftShader (the CPU
rasterizer), waits `--wait` seconds of virtual time for it to load and draw, and saves the page.
The viewer opens at the end of the timeline, so the picture shows the episode's last step.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def screenshot(
    rrd: Path, out: Path, size: str = "1600,1000", wait_s: float = 90.0, settle_s: float = 8.0
) -> Path:
    browser = (
        shutil.which("chromium")
        or shutil.which("chromium-browser")
        or shutil.which("google-chrome")
    )
    if browser is None:
        raise SystemExit("error: no chromium found (apt-get install chromium)")
    files = [str(rrd), *map(str, sorted(rrd.parent.glob("*.rbl")))]
    port, grpc = _free_port(), _free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "rerun", *files, "--web-viewer", "--web-viewer-port", str(port),
         "--port", str(grpc)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.time() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).close()
                break
            except OSError:
                if server.poll() is not None or time.time() > deadline:
                    raise SystemExit("error: the rerun web viewer did not start") from None
                time.sleep(0.5)
        while True:  # the recordings' gRPC server too, then let it load the files
            try:
                socket.create_connection(("127.0.0.1", grpc), timeout=2).close()
                break
            except OSError:
                if server.poll() is not None or time.time() > deadline:
                    raise SystemExit("error: the rerun gRPC server did not start") from None
                time.sleep(0.5)
        time.sleep(settle_s)
        url = f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl"
        out.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(
            [browser, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", f"--window-size={size}",
             f"--virtual-time-budget={int(wait_s * 1000)}", f"--screenshot={out}", url],
            check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=wait_s + 120,
        )  # fmt: skip
    finally:
        server.terminate()
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--size", default="1600,1000", help="window size W,H")
    ap.add_argument("--wait", type=float, default=90.0, help="seconds of virtual time to wait")
    args = ap.parse_args()
    print(screenshot(args.rrd, args.out, args.size, args.wait))


if __name__ == "__main__":
    main()
