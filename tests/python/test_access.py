"""``htetro._access``: the Host, Origin and token rules every view applies, case by case."""

from __future__ import annotations

from pathlib import Path

import pytest

from htetro._access import TOKEN_COOKIE, Access, AccessError, read_token_file, require_token

TOKEN = "0123456789abcdef0123"


def check(access: Access, host: str, origin: str | None = None, path: str = "/",
          **headers: str) -> int | None:
    h = {"Host": host, **headers}
    if origin is not None:
        h["Origin"] = origin
    refusal = access.check(path, h)
    return None if refusal is None else refusal.status


def test_loopback_accepts_its_own_names_and_refuses_a_rebound_one() -> None:
    a = Access("127.0.0.1", 8000)
    for host in ("127.0.0.1:8000", "localhost:8000", "[::1]:8000", "LOCALHOST"):
        assert check(a, host) is None, host
    for host in ("evil.example", "evil.example:8000", "192.168.1.20:8000", "", "127.0.0.1.evil.example"):
        assert check(a, host) == 403, host
    assert check(Access("127.0.0.1", 8000, allowed_hosts=["robot.lab"]), "robot.lab:8000") is None


def test_origins_must_be_this_server_or_allowed() -> None:
    a = Access("127.0.0.1", 8000, allowed_origins=["https://app.foxglove.dev/"])
    assert check(a, "localhost:8000") is None  # a program: no Origin
    assert check(a, "localhost:8000", "http://localhost:8000") is None
    assert check(a, "localhost:8000", "http://127.0.0.1:8000") is None
    assert check(a, "localhost:8000", "https://app.foxglove.dev") is None
    for origin in ("http://localhost:3000",  # another local port's page
                   "http://evil.example:8000", "null", "file://", "https://app.foxglove.dev.evil.example",
                   "chrome-extension://abc"):
        assert check(a, "localhost:8000", origin) == 403, origin


def test_beyond_loopback_a_token_is_required_to_start_and_to_talk(tmp_path: Path) -> None:
    with pytest.raises(AccessError, match="--token-file"):
        Access("0.0.0.0", 8000)
    with pytest.raises(AccessError, match="--token-file"):
        require_token("192.168.1.20", None)
    require_token("127.0.0.1", None)
    require_token("localhost", None)
    a = Access("0.0.0.0", 8000, token=TOKEN)
    assert check(a, "192.168.1.20:8000") == 401
    assert check(a, "192.168.1.20:8000", path=f"/?token={TOKEN}") is None
    assert check(a, "192.168.1.20:8000", path="/?token=wrong") == 401
    assert check(a, "192.168.1.20:8000", Authorization=f"Bearer {TOKEN}") is None
    assert check(a, "192.168.1.20:8000", Cookie=f"other=1; {TOKEN_COOKIE}={TOKEN}") is None
    assert check(a, "192.168.1.20:8000", Cookie=f"{TOKEN_COOKIE}=nope") == 401
    # on every interface any address of the machine is a fine Host, a name still is not
    assert check(a, "evil.example:8000", path=f"/?token={TOKEN}") == 403
    cookie = a.token_cookie(f"/?token={TOKEN}")
    assert cookie is not None and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert a.token_cookie("/?token=wrong") is None


def test_the_token_file_is_one_secret_line(tmp_path: Path) -> None:
    f = tmp_path / "token"
    f.write_text(f"{TOKEN}\n")
    assert read_token_file(f) == TOKEN
    for bad in ("", "short\n", "two words here for a token\n"):
        f.write_text(bad)
        with pytest.raises(AccessError, match="one secret") as e:
            read_token_file(f)
        assert "\n" not in str(e.value)
    with pytest.raises(AccessError, match="cannot read"):
        read_token_file(tmp_path / "missing")


def test_read_only_says_so() -> None:
    assert "read-only" in (Access("127.0.0.1", read_only=True).command_refusal() or "")
    assert Access("127.0.0.1").command_refusal() is None
