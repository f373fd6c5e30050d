"""demos/web/serve.py on its own (no browser): what it serves, to whom, and how it answers a
URL the file system cannot name (issue 27)."""

from __future__ import annotations

import importlib.util
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

WEB = Path(__file__).resolve().parents[1] / "demos" / "web"


def serve_module() -> Any:
    """demos/web/serve.py as a module (it is a script, not part of the package); test_web.py
    uses it too."""
    spec = importlib.util.spec_from_file_location("web_serve", WEB / "serve.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture()
def server(tmp_path: Path) -> Iterator[int]:
    export = tmp_path / "export"
    export.mkdir()
    (export / "manifest.json").write_text('{"secret": "the export"}\n')
    (tmp_path / "outside.txt").write_text("outside the export\n")
    httpd = serve_module().make_server(export)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield int(httpd.server_address[1])
    finally:
        httpd.shutdown()
        httpd.server_close()


def request(port: int, target: str, host: str | None) -> tuple[int, bytes]:
    """One raw HTTP/1.0 request (raw, so that any bytes reach the server as sent): the status
    and the body; status 0 when the server closed the connection without an answer."""
    lines = [f"GET {target} HTTP/1.0"] + ([f"Host: {host}"] if host is not None else [])
    with socket.create_connection(("127.0.0.1", port), timeout=10) as conn:
        conn.sendall(("\r\n".join(lines) + "\r\n\r\n").encode("latin-1"))
        data = b""
        while chunk := conn.recv(65536):
            data += chunk
    if not data:
        return 0, b""
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split()[1]), body


def test_the_export_is_served_to_this_machine_by_name(server: int) -> None:
    for host in ("127.0.0.1", f"127.0.0.1:{server}", f"localhost:{server}", "[::1]"):
        status, body = request(server, "/export/manifest.json", host)
        assert status == 200 and b"the export" in body, host


def test_a_dns_rebinding_host_gets_403_not_the_export(server: int) -> None:
    """A page on evil.example that points its own name at 127.0.0.1 sends Host: evil.example;
    without a Host check it could read the export."""
    for host in (f"evil.example:{server}", "evil.example", "127.0.0.1.evil.example", "", None):
        status, body = request(server, "/export/manifest.json", host)
        assert status == 403 and b"the export" not in body, host


def test_a_nul_byte_in_the_url_is_a_404_not_a_dropped_connection(server: int) -> None:
    for target in ("/%00", "/export/%00manifest.json", "/export/manifest.json%00.png",
                   "/index.html%00"):
        status, _ = request(server, target, "127.0.0.1")
        assert status == 404, target
    assert request(server, "/export/manifest.json", "127.0.0.1")[0] == 200  # still serving


def test_nothing_outside_the_folders_is_served(server: int) -> None:
    for target in ("/export/../outside.txt", "/export/%2e%2e/outside.txt", "/../../etc/passwd"):
        status, body = request(server, target, "127.0.0.1")
        assert status == 404 and b"outside" not in body, target
