"""Where the live server listens: `HOST:PORT`, `[IPv6]:PORT`, `HOST` or `PORT`."""
from __future__ import annotations

import ipaddress

from ..errors import ParameterError

DEFAULT_HOST = "127.0.0.1"   # loopback: nothing off this machine reaches it unless asked
DEFAULT_PORT = 8765          # the port Foxglove and Lichtblick offer by default


def parse_address(text: str | None) -> tuple[str, int]:
    """(host, port) from the user's text; None or "" gives the defaults.

    A bare number is a port on the default host; a bare name or address is a host on the
    default port. Port 0 asks the system for a free port (the server reports which)."""
    text = (text or "").strip()
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    if text.startswith("["):
        host, sep, rest = text[1:].partition("]")
        if not sep or (rest and not rest.startswith(":")):
            raise ParameterError(f"live address {text!r}: write an IPv6 host as [ADDRESS]:PORT")
        port_text = rest[1:] if rest else ""
    elif text.isdigit():
        host, port_text = DEFAULT_HOST, text
    elif text.count(":") == 1:
        host, port_text = text.split(":")
    elif ":" in text:
        raise ParameterError(f"live address {text!r}: write an IPv6 host as [ADDRESS]:PORT")
    else:
        host, port_text = text, ""
    if not host:
        host = DEFAULT_HOST
    if not port_text:
        return host, DEFAULT_PORT
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ParameterError(f"live address {text!r}: the port must be a number 0..65535")
    return host, int(port_text)


def format_address(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def is_loopback(host: str) -> bool:
    """True for a loopback address or `localhost`: only this machine can connect."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False   # a host name: it may resolve beyond this machine
