"""Network addresses as the command lines take them: ``HOST:PORT``."""

from __future__ import annotations


def host_port(text: str, default_host: str | None = None) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port); ':PORT' takes ``default_host`` when there is one. A
    ValueError naming the text otherwise."""
    host, _, port = text.rpartition(":")
    host = host or (default_host or "")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got '{text}'")
    return host, int(port)
