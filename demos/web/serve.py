"""Serve the browser runtime (this folder) and one export at ``/export/``, on this machine only.

    cd demos/web && npm ci            # onnxruntime-web into node_modules/, once
    python demos/web/serve.py runs/my-run/onnx     # then open the address it prints

The export must be a native one with a bundle (``npcskills export --format onnx --bundle``).
Only files inside this folder or inside the export folder are served, and only to a request
whose ``Host`` is this machine by name (``localhost``, ``127.0.0.1``, ``[::1]``): a web page
elsewhere that points a name of its own at 127.0.0.1 (DNS rebinding) gets 403, not the
export. A URL the file system cannot name (a NUL byte in it) is a 404, not a dropped
connection.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import posixpath
import urllib.parse
from pathlib import Path

WEB_ROOT = Path(__file__).resolve().parent
EXPORT_PREFIX = "/export/"
LOCAL_NAMES = ("localhost", "127.0.0.1", "::1")
"""The Host names served (the server listens on 127.0.0.1 only)."""


class Handler(http.server.SimpleHTTPRequestHandler):
    """Static files; ``/export/...`` from the export folder. WebAssembly gets its MIME type
    (``WebAssembly.instantiateStreaming`` refuses another)."""

    extensions_map = {
        **http.server.SimpleHTTPRequestHandler.extensions_map,
        ".wasm": "application/wasm",
        ".mjs": "text/javascript",
        ".js": "text/javascript",
    }
    export_dir: Path = WEB_ROOT / "export"

    def translate_path(self, path: str) -> str:
        url_path = urllib.parse.unquote(urllib.parse.urlsplit(path).path)
        root, rest = WEB_ROOT, url_path
        if url_path.startswith(EXPORT_PREFIX):
            root, rest = self.export_dir, url_path[len(EXPORT_PREFIX) :]
        nowhere = str(root / "__outside__")  # a 404, never a file outside the folder
        if "\0" in rest:
            return nowhere  # no file has a NUL in its name (os calls raise ValueError)
        parts = [p for p in posixpath.normpath(rest).split("/") if p not in ("", ".", "..")]
        try:
            target = root.joinpath(*parts).resolve()
        except (OSError, RuntimeError, ValueError):  # a link loop, a name too long
            return nowhere
        if target != root.resolve() and root.resolve() not in target.parents:
            return nowhere
        return str(target)

    def _host_is_local(self) -> bool:
        """The request names this machine: DNS rebinding gives a page elsewhere a name of
        its own that resolves to 127.0.0.1, and its requests carry that name as Host."""
        host = self.headers.get("Host")
        if not host:
            return False
        try:
            name = urllib.parse.urlsplit(f"//{host}").hostname
        except ValueError:
            return False
        bound = self.server.server_address
        return name in LOCAL_NAMES or (isinstance(bound, tuple) and name == bound[0])

    def do_GET(self) -> None:  # noqa: N802 - the base's name
        if not self._host_is_local():
            self.send_error(403, "Host is not this machine (localhost, 127.0.0.1 or [::1])")
            return
        super().do_GET()

    def do_HEAD(self) -> None:  # noqa: N802 - the base's name
        if not self._host_is_local():
            self.send_error(403, "Host is not this machine (localhost, 127.0.0.1 or [::1])")
            return
        super().do_HEAD()

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - the base's name
        pass


def make_server(export_dir: Path, port: int = 0) -> http.server.ThreadingHTTPServer:
    """A server on 127.0.0.1 (``port`` 0: any free one) for this folder and ``export_dir``."""
    handler = type("ExportHandler", (Handler,), {"export_dir": Path(export_dir).resolve()})
    return http.server.ThreadingHTTPServer(("127.0.0.1", port), functools.partial(handler))


def main() -> None:
    parser = argparse.ArgumentParser(description="Serve demos/web with one npcskills export.")
    parser.add_argument("export", type=Path, help="an export folder (native, with --bundle)")
    parser.add_argument("--port", type=int, default=8000)
    args = parser.parse_args()
    if not (args.export / "manifest.json").is_file():
        parser.error(f"{args.export}: no manifest.json (an `npcskills export` folder?)")
    if not (WEB_ROOT / "node_modules" / "onnxruntime-web").is_dir():
        parser.error(f"{WEB_ROOT}/node_modules/onnxruntime-web missing: run `npm ci` there")
    server = make_server(args.export, args.port)
    print(f"open http://127.0.0.1:{server.server_address[1]}/ (Ctrl-C stops)")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
