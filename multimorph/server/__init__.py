"""The web app's server: `multimorph serve`. A stdlib `ThreadingHTTPServer` that keeps one session
in a data folder and answers the front end (web/, built into static/) through the library; the
contract is notes/web-api.md of the project."""

from __future__ import annotations

import os
from pathlib import Path

from .app import DEFAULT_MAX_UPLOAD, MultimorphServer, make_server, mesh_binary
from .session import Session

__all__ = ["DEFAULT_MAX_UPLOAD", "MultimorphServer", "Session", "default_data_dir", "make_server", "mesh_binary",
           "serve"]


def default_data_dir() -> Path:
    """$XDG_DATA_HOME/multimorph/session, or ~/.local/share/multimorph/session."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "multimorph" / "session"


def serve(meshes=(), host="127.0.0.1", port=8765, data_dir=None, max_upload=DEFAULT_MAX_UPLOAD, open_browser=False,
          out=None) -> None:
    """Start the server, add `meshes` (paths, all or none) to the session, print the address line
    and serve until Ctrl+C."""
    import signal
    import sys
    import threading
    import webbrowser

    def stop(signum, frame):
        raise KeyboardInterrupt

    server = make_server(data_dir or default_data_dir(), host=host, port=port, max_upload=max_upload)
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, stop) if main else None  # `kill` stops it as Ctrl+C does
    try:
        if meshes:
            server.session.add_files(meshes)
        if not server.loopback:
            print(f"multimorph: warning: {host} is reachable from other machines; anyone who can reach it "
                  "can read and change this session", file=sys.stderr, flush=True)
        print(f"multimorph: serving {server.url} (Ctrl+C stops)", file=out or sys.stdout, flush=True)
        if open_browser:
            webbrowser.open(server.url)
        server.serve_forever()
    except KeyboardInterrupt:  # Ctrl+C or SIGTERM, at any moment once the server exists
        pass
    finally:
        server.server_close()
        if main and previous is not None:
            signal.signal(signal.SIGTERM, previous)
