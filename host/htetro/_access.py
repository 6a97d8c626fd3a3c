"""Who may reach a server that drives the robot: the Host, Origin and token checks of every view
(``htetro dash``, ``htetro bridge``) and of anything else that serves the robot over HTTP or
WebSocket.

A browser is the danger: any page it shows can send requests to a server on this machine or the
local network. Three checks stop it, each answered with one line:

- **Host** (DNS rebinding: a name the attacker controls made to resolve to this machine): the
  request's ``Host`` must name this server: a loopback name, the address it listens on, this
  machine's own name, any IP address when listening on every interface, or a name allowed with
  ``allowed_hosts``. Anything else: 403.
- **Origin** (a page of another site or another local port; browsers send it on every WebSocket
  handshake and on every POST, and apply no CORS rule to WebSockets): absent (a program, not a
  page) or this server's own origin (scheme, a host that passes the Host check, the same port) or
  one of ``allowed_origins``. Anything else, ``null`` included: 403.
- **Token**, required when listening beyond loopback (:func:`require_token` refuses to start
  without one): ``Authorization: Bearer TOKEN``, ``?token=TOKEN`` in the URL or the
  ``htetro_token`` cookie (which :meth:`Access.token_cookie` sets once a page was opened with
  ``?token=``). Missing or wrong: 401.

Use::

    access = Access("0.0.0.0", token=read_token_file("robot.token"), read_only=False)
    access.port = server_port                      # once bound (port 0 picks one)
    refusal = access.check(path, headers)          # None, or Refusal(status, reason)
    if refusal is None and is_command and (why := access.command_refusal()): ...

``headers`` is anything with a case-insensitive ``get`` (``http.server``'s message) or a plain dict
(looked up case-insensitively).
"""

from __future__ import annotations

import hmac
import ipaddress
import socket
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from http.cookies import CookieError, SimpleCookie
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from .errors import HtetroError

__all__ = ["TOKEN_COOKIE", "Access", "AccessError", "Refusal", "is_loopback", "read_token_file",
           "require_token"]

TOKEN_COOKIE = "htetro_token"
MIN_TOKEN_CHARS = 16
_LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost")
_WILDCARDS = ("", "0.0.0.0", "::")


class AccessError(HtetroError):
    """A server cannot start with these access settings (said in one line)."""


@dataclass(frozen=True)
class Refusal:
    """Why a request is refused: the HTTP status (401, 403) and one line."""

    status: int
    reason: str


def _ip(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(text.strip("[]"))
    except ValueError:
        return None


def is_loopback(host: str) -> bool:
    """Whether listening on ``host`` is reachable from this machine only."""
    ip = _ip(host)
    return host.lower() in _LOOPBACK_NAMES if ip is None else ip.is_loopback


def read_token_file(path: str | Path) -> str:
    """The token in ``path``: its first line, stripped; at least MIN_TOKEN_CHARS characters."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AccessError(f"cannot read the token file {path}: {exc}") from None
    lines = text.strip().splitlines()
    token = lines[0].strip() if lines else ""
    if len(token) < MIN_TOKEN_CHARS or any(c.isspace() for c in token):
        raise AccessError(f"the token file {path} must hold one secret of at least {MIN_TOKEN_CHARS} "
                          "characters without spaces on its first line (e.g. `openssl rand -hex 16`)")
    return token


def require_token(listen_host: str, token: str | None, what: str = "this server") -> None:
    """Refuse (AccessError) to listen beyond loopback without a token."""
    if token is None and not is_loopback(listen_host):
        raise AccessError(f"{what} on {listen_host or '*'} would let anyone on the network drive the robot: "
                          "give --token-file FILE (a secret on one line) or listen on 127.0.0.1")


def _header(headers: Any, name: str) -> str | None:
    if isinstance(headers, Mapping):
        for key, value in headers.items():
            if str(key).lower() == name.lower():
                return str(value)
        return None
    value = headers.get(name)
    return None if value is None else str(value)


def _split_host(netloc: str) -> tuple[str, int | None]:
    """("host", port or None) of a Host header or an origin's netloc; ("", None) if malformed."""
    try:
        parts = urlsplit(f"//{netloc}")
        return (parts.hostname or "").rstrip(".").lower(), parts.port
    except ValueError:
        return "", None


class Access:
    """The access rules of one server listening on ``listen_host`` (set :attr:`port` once bound)."""

    def __init__(self, listen_host: str, port: int = 0, *, token: str | None = None,
                 read_only: bool = False, allowed_origins: Iterable[str] = (),
                 allowed_hosts: Iterable[str] = (), scheme: str = "http") -> None:
        require_token(listen_host, token)
        self.listen_host = listen_host
        self.port = port
        self.token = token
        self.read_only = read_only
        self.scheme = scheme
        self.allowed_origins = frozenset(o.rstrip("/").lower() for o in allowed_origins)
        names = {*_LOOPBACK_NAMES, "127.0.0.1", "::1", *(h.lower() for h in allowed_hosts)}
        self._wildcard = listen_host in _WILDCARDS
        if self._wildcard:
            names |= _own_names()
        else:
            names.add(listen_host.lower().strip("[]"))
        self.allowed_hosts = frozenset(names)

    # ------------------------------------------------------------------------------ the checks

    def host_allowed(self, hostname: str) -> bool:
        name = hostname.lower().strip("[]").rstrip(".")
        if name in self.allowed_hosts:
            return True
        ip = _ip(name)
        return ip is not None and (ip.is_loopback or self._wildcard)

    def check(self, path: str, headers: Any) -> Refusal | None:
        """None if the request may be served; else why not. ``path`` is the request target (its
        query may carry the token)."""
        host_header = _header(headers, "Host")
        hostname, _ = _split_host(host_header or "")
        if not hostname or not self.host_allowed(hostname):
            return Refusal(403, f"Host {host_header!r} is not this server (allowed: a loopback name, "
                                "the address it listens on, or an --allow-host name)")
        origin = _header(headers, "Origin")
        if origin is not None and not self.origin_allowed(origin):
            return Refusal(403, f"Origin {origin!r} may not use this server (allowed: its own pages, "
                                "or an --allow-origin)")
        if self.token is not None and not self._token_ok(path, headers):
            return Refusal(401, "a token is needed: open the page with ?token=TOKEN, or send "
                                "'Authorization: Bearer TOKEN'")
        return None

    def origin_allowed(self, origin: str) -> bool:
        origin = origin.strip().rstrip("/").lower()
        if origin in self.allowed_origins:
            return True
        scheme, sep, netloc = origin.partition("://")
        if not sep or scheme not in ("http", "https"):
            return False  # "null" (a sandboxed page, a file), or garbage
        hostname, port = _split_host(netloc)
        default_port = 443 if scheme == "https" else 80
        return bool(hostname) and self.host_allowed(hostname) and (port or default_port) == self.port

    def command_refusal(self) -> str | None:
        """Why commands are refused here (read-only), or None."""
        return "this view is read-only: commands are refused" if self.read_only else None

    def token_cookie(self, path: str) -> str | None:
        """A ``Set-Cookie`` value when ``path`` carries the right ``?token=``: the page's own later
        requests (its event stream, its commands) then carry the token without it in their URLs."""
        if self.token is None or not self._query_token_ok(path):
            return None
        return f"{TOKEN_COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict"

    # ------------------------------------------------------------------------------- private

    def _token_ok(self, path: str, headers: Any) -> bool:
        auth = _header(headers, "Authorization") or ""
        scheme, _, value = auth.partition(" ")
        if scheme.lower() == "bearer" and self._same(value.strip()):
            return True
        if self._query_token_ok(path):
            return True
        cookie = _header(headers, "Cookie")
        if cookie:
            jar: SimpleCookie = SimpleCookie()
            try:
                jar.load(cookie)
            except CookieError:
                return False
            morsel = jar.get(TOKEN_COOKIE)
            return morsel is not None and self._same(morsel.value)
        return False

    def _query_token_ok(self, path: str) -> bool:
        try:
            query = parse_qs(urlsplit(path).query)
        except ValueError:
            return False
        return any(self._same(v) for v in query.get("token", []))

    def _same(self, given: str) -> bool:
        assert self.token is not None
        return hmac.compare_digest(given.encode(), self.token.encode())


def _own_names() -> set[str]:
    """This machine's names, as a browser on the network may reach it."""
    names: set[str] = set()
    try:
        host = socket.gethostname().lower()
        names |= {host, f"{host}.local", socket.getfqdn().lower()}
    except OSError:
        pass
    return {n for n in names if n}
