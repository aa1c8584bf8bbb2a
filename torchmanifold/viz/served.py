"""What the viewers share (:class:`~.viewer.Viewer`, :class:`~.plane.PlaneViewer`): a viser
server on a host and port, its address, the scene's node names, a frame slider played by a
thread, and closing (also as a context manager)."""
from __future__ import annotations

import contextlib
import io
import socket
import threading


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on now (the OS's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host if host not in ("", "0.0.0.0") else "127.0.0.1", 0))
        return int(s.getsockname()[1])


def check_port(port) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ValueError(f"port: expected an integer 1..65535 or None (a free port), got {port!r}")
    return port


class ServedScene:
    """A scene served by viser (subclasses call :meth:`_serve` and :meth:`_start_player`, set
    ``_slider`` and define ``_play_loop``)."""

    def _serve(self, viser, host: str, port: int | None) -> None:
        port = free_port(host) if port is None else check_port(port)
        with contextlib.redirect_stdout(io.StringIO()):     # viser's banner: .url says it
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self._host = "localhost" if host in ("", "0.0.0.0") else host

    def _start_player(self, name: str) -> None:
        self._stop = threading.Event()
        self._player = threading.Thread(target=self._play_loop, daemon=True, name=name)
        self._player.start()

    @property
    def url(self) -> str:
        return f"http://{self._host}:{self.server.get_port()}"

    @property
    def nodes(self) -> list[str]:
        """The names of the scene's nodes (sorted)."""
        return sorted(self.server.scene._handle_from_node_name)

    @property
    def frame_slider(self):
        """The frame slider's GUI handle (``.min``, ``.max``, ``.value``)."""
        return self._slider

    def close(self) -> None:
        """Stop playing and serving."""
        self._stop.set()
        self._player.join(timeout=2.0)
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["ServedScene", "check_port", "free_port"]
