"""The Rerun viewer: the SDK's executable, started on 127.0.0.1, web or native."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = [
    "free_port",
    "rerun_binary",
    "start_viewer",
    "wait_port",
]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_port(port: int, proc: subprocess.Popen[bytes], timeout: float) -> None:
    from dtem.tools.meshtool import ToolError

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ToolError(f"the Rerun viewer exited at start (code {proc.returncode})")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)  # polling a local port until it listens, not discovery
    raise ToolError(f"the Rerun viewer did not listen on 127.0.0.1:{port} in {timeout:g} s")


def rerun_binary() -> str:
    """The ``rerun`` executable the SDK ships. Run directly, not through ``python -m
    rerun``, whose wrapper process would leave the viewer running when ended."""
    import os

    from dtem.tools.meshtool import ToolError

    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli
    except ImportError:
        raise ToolError("the Rerun viewer is not installed (pip install rerun-sdk)") from None
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.is_file():
        raise ToolError(f"the Rerun viewer is missing: {exe}")
    return str(exe)


def start_viewer(*, web: bool) -> tuple[subprocess.Popen[bytes], str, str | None]:
    """Start ``rerun`` bound to 127.0.0.1: the web viewer (``web``) or the native one.
    Returns the process, the gRPC URL to stream to and the web viewer's URL."""
    grpc = free_port()
    cmd = [rerun_binary(), "--bind", "127.0.0.1", "--port", str(grpc)]
    http = None
    if web:
        http = free_port()
        cmd += ["--serve-web", "--web-viewer-port", str(http)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_port(grpc, proc, 30.0)
        if http is not None:  # the page URL is handed out: it must answer already
            wait_port(http, proc, 30.0)
    except BaseException:
        proc.terminate()
        proc.wait(10)
        raise
    url = f"rerun+http://127.0.0.1:{grpc}/proxy"
    page = None if http is None else f"http://127.0.0.1:{http}/?url={url}"
    return proc, url, page
