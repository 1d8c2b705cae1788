"""The panel's address and request rules: loopback by default, a token anywhere else, and no
command from another site's page or through a rebinding name."""

from __future__ import annotations

import argparse

import pytest

from screwdrive.executive.panel.bind import (
    Bind,
    PanelError,
    bind_arg,
    check_request,
    panel_token,
    parse_bind,
    token_arg,
)

LOOP = Bind("127.0.0.1", 8765)
LAN = Bind("0.0.0.0", 8765)
GET_HEADERS = {"Host": "127.0.0.1:8765"}
POST_HEADERS = {"Host": "127.0.0.1:8765", "X-Screwdrive-Panel": "1", "Origin": "http://127.0.0.1:8765"}


@pytest.mark.parametrize(("text", "host", "port"), [
    ("8765", "127.0.0.1", 8765), (":8765", "127.0.0.1", 8765), ("0.0.0.0:80", "0.0.0.0", 80),
    ("[::1]:9000", "::1", 9000), ("robot.local:0", "robot.local", 0), ("localhost:1", "localhost", 1)])
def test_parse_bind(text, host, port):
    assert parse_bind(text) == Bind(host, port)


@pytest.mark.parametrize("text", ["", "abc", "host:", "1:2:3", "65536", "-1", "host:port"])
def test_parse_bind_refuses_with_one_line(text):
    with pytest.raises(PanelError, match=r"\[HOST:\]PORT|brackets"):
        parse_bind(text)
    with pytest.raises(argparse.ArgumentTypeError):
        bind_arg(text)


def test_loopback_needs_no_token_and_any_other_bind_gets_one():
    assert LOOP.loopback and Bind("::1", 1).loopback and Bind("localhost", 1).loopback
    assert not LAN.loopback and not Bind("192.0.2.7", 1).loopback
    assert panel_token(LOOP, None) == ("", False)
    token, generated = panel_token(LAN, None)
    assert generated and len(token) >= 16
    assert panel_token(LAN, "s3cret-token") == ("s3cret-token", False)
    assert panel_token(LOOP, "s3cret-token") == ("s3cret-token", False)  # given: checked on loopback too
    with pytest.raises(PanelError, match="at least 8"):
        panel_token(LAN, "short")
    with pytest.raises(argparse.ArgumentTypeError, match="at least 8"):
        token_arg("has space")


def test_url_names_a_reachable_address_and_the_token():
    assert LOOP.url() == "http://127.0.0.1:8765/"
    assert LAN.url("abc") == "http://127.0.0.1:8765/?token=abc"
    assert Bind("::1", 5).url() == "http://[::1]:5/"


def test_token_is_checked_on_every_request():
    lan_get = {"Host": "192.0.2.7:8765"}
    assert check_request(method="GET", headers=lan_get, query={}, token="tok-12345", bind=LAN).status == 401
    assert check_request(method="GET", headers=lan_get, query={"token": "wrong-123"}, token="tok-12345",
                         bind=LAN).status == 401
    assert check_request(method="GET", headers=lan_get, query={"token": "tok-12345"}, token="tok-12345", bind=LAN).ok
    assert check_request(method="GET", headers={**lan_get, "X-Panel-Token": "tok-12345"}, query={},
                         token="tok-12345", bind=LAN).ok
    assert check_request(method="GET", headers=lan_get, query={}, token="", bind=LAN).ok is True


def test_loopback_refuses_a_rebinding_host_name():
    assert check_request(method="GET", headers=GET_HEADERS, query={}, token="", bind=LOOP).ok
    assert check_request(method="GET", headers={"Host": "localhost:8765"}, query={}, token="", bind=LOOP).ok
    assert check_request(method="GET", headers={"Host": "[::1]:8765"}, query={}, token="", bind=LOOP).ok
    bad = check_request(method="GET", headers={"Host": "evil.example:8765"}, query={}, token="", bind=LOOP)
    assert bad.status == 403 and "loopback" in bad.reason


def test_a_command_needs_the_panel_header_and_the_same_origin():
    assert check_request(method="POST", headers=POST_HEADERS, query={}, token="", bind=LOOP).ok
    no_origin = {k: v for k, v in POST_HEADERS.items() if k != "Origin"}  # a terminal client sends none
    assert check_request(method="POST", headers=no_origin, query={}, token="", bind=LOOP).ok
    no_header = {k: v for k, v in POST_HEADERS.items() if k != "X-Screwdrive-Panel"}
    assert check_request(method="POST", headers=no_header, query={}, token="", bind=LOOP).status == 403
    other_site = {**POST_HEADERS, "Origin": "http://evil.example"}
    refused = check_request(method="POST", headers=other_site, query={}, token="", bind=LOOP)
    assert refused.status == 403 and "cross-origin" in refused.reason
