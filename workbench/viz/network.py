"""Where the viewer's servers listen: the ``--bind`` address, the ports, the URLs to print.

Checked before anything listens, so that a bad address or a taken port is a one-line refusal:
rerun's ``GrpcServerSink`` binds on a background thread and only logs a failure (a taken port
left ``serving …`` printed over a server that never listened; a host name raised from deep in
``set_sinks``).
"""

from __future__ import annotations

import errno
import ipaddress
import socket
from urllib.parse import quote

from workbench.errors import ConfigError

LOOPBACK = "127.0.0.1"


def bind_address(text: str) -> str:
    """``--bind`` as an IP literal (``localhost`` is taken as 127.0.0.1).

    Raises
    ------
    ConfigError
        ``text`` is not an IPv4 or IPv6 address.
    """
    text = (text or "").strip()
    if text.lower() == "localhost":
        return LOOPBACK
    try:
        return str(ipaddress.ip_address(text.strip("[]")))
    except ValueError:
        raise ConfigError(f"--bind {text!r}: not an IP address; give one of this machine's "
                          f"addresses (`ip -brief addr` lists them), or leave it out for "
                          f"{LOOPBACK} (this machine only)") from None


def is_local_only(bind: str) -> bool:
    return ipaddress.ip_address(bind).is_loopback


def is_every_interface(bind: str) -> bool:
    return ipaddress.ip_address(bind).is_unspecified


def claim(bind: str, port: int, what: str, option: str) -> None:
    """Refuse a port that another program holds, or an address this machine does not have.

    A test bind with ``SO_REUSEADDR``, as the servers themselves set it (a port left in
    TIME_WAIT by the previous session stays usable; one held by a listener does not).

    Parameters
    ----------
    bind, port : the address and TCP port the server is about to listen on.
    what : what listens there, for the message ("the viewer page").
    option : how the user picks another port ("--viewer web=PORT").
    """
    family = socket.AF_INET6 if ipaddress.ip_address(bind).version == 6 else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((bind, port))
        except OSError as exc:
            raise ConfigError(refusal(exc, bind, port, what, option)) from None


def refusal(exc: OSError, bind: str, port: int, what: str, option: str) -> str:
    if exc.errno == errno.EADDRINUSE:
        return (f"port {port} on {bind} ({what}) is in use by another program (another "
                f"viewer or workbench session?); choose a free one with {option}")
    if exc.errno == errno.EADDRNOTAVAIL:
        return (f"--bind {bind}: no network interface of this machine has that address "
                f"(`ip -brief addr` lists them); leave --bind out for {LOOPBACK}")
    if exc.errno == errno.EACCES:
        return f"port {port} ({what}) needs root; choose one above 1023 with {option}"
    return f"cannot listen on {host_port(bind, port)} ({what}): {exc.strerror}"


def host_port(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def url_host(bind: str) -> str:
    """The host a browser on this machine uses for ``bind`` (0.0.0.0 and :: are not one)."""
    if is_every_interface(bind):
        return LOOPBACK if ipaddress.ip_address(bind).version == 4 else "::1"
    return bind


def stream_url(bind: str, port: int) -> str:
    """The gRPC address a viewer connects to: ``rerun+http://HOST:PORT/proxy``."""
    return f"rerun+http://{host_port(url_host(bind), port)}/proxy"


def page_url(bind: str, page_port: int, stream_port: int) -> str:
    """The one URL that opens the session: the page, told where the stream is (``?url=``,
    percent-encoded as rerun's own server prints it)."""
    return (f"http://{host_port(url_host(bind), page_port)}/"
            f"?url={quote(stream_url(bind, stream_port), safe='')}")


def page_origins(bind: str, page_port: int) -> list[str]:
    """The origins the page is loaded from, which the gRPC server must allow (CORS): rerun's
    default allows only localhost and rerun.io, so a page served on a LAN address would be
    refused."""
    if is_every_interface(bind):
        return [f"http://*:{page_port}"]
    return [f"http://{host_port(bind, page_port)}"]
