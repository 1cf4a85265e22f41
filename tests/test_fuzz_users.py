"""Fuzzing the readers of what a user types for `moldosc serve`: the users
file (and variable) and the two endpoints. Whatever the input, the reader
returns a valid value or raises ConfigError with a one-line message that
shows no password; never another exception.

`MOLDOSC_HYPOTHESIS_PROFILE=fuzz` (or `--hypothesis-profile fuzz`) runs the
long search; the default run tries a fixed set of inputs.
"""

import ipaddress

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from moldosc.errors import ConfigError
from moldosc.serve.endpoints import parse_opcua, parse_udp
from moldosc.serve.users import Account, load_users, parse_users, parse_users_file

pytestmark = pytest.mark.fuzz

#: Every generated password holds this mark, and no name does: a message holding it echoed a password.
MARK = "§"

names = st.text(st.characters(blacklist_characters=MARK + ":"), min_size=0, max_size=12)
passwords = st.builds(lambda a, b: a + MARK + b, st.text(max_size=8), st.text(max_size=8))
separators = st.sampled_from(["\n", "\r\n", "\r", "", "\x00", "\u2028", "\x85", "\t"])
#: Lines as a careless user writes them: good entries, entries with pieces missing, comments, noise.
lines = st.one_of(
    st.builds(lambda n, p: f"{n}:{p}", names, passwords),
    st.builds(lambda n, p: f" {n} : {p} ", names, passwords),
    passwords,  # a line without the colon: it may be a password, it must never be shown
    st.builds(lambda n: f"{n}:", names),
    st.builds(lambda p: f":{p}", passwords),
    st.builds(lambda n: f"# {n}", names),
    st.just(""),
    st.text(max_size=20).map(lambda t: t.replace(MARK, "")),
)


def _one_line(exc: ConfigError, *, source: str = "") -> str:
    text = str(exc)
    assert "\n" not in text and "\r" not in text and len(text) < 400 + len(source), text
    assert not any(not c.isprintable() for c in text), text
    return text


def _valid(users: dict[str, Account]) -> None:
    for name, account in users.items():
        password = account.secret
        assert name and password and ":" not in name and name == name.strip() and account.role == "operator"
        assert not any(c in "\n\r\x00" for c in name + password)


@given(st.binary(max_size=400))
@example(b"\xff\xfe\x00a\x00:\x00b")  # UTF-16 with its byte-order mark
@example(b"\xef\xbb\xbfalice:pw\r\n")
@example(b"a:b\nc:d\na:e")
@example(b"\xc2\xa7\t:\xc2\xa7\n")  # a password line run into the next: its "name" is not shown
def test_any_bytes_give_users_or_one_line(data):
    try:
        users = parse_users_file(data)
    except ConfigError as exc:
        _one_line(exc)
        assert exc.key == "users"
        return
    assert users, "a file with no users is refused"
    _valid(users)


@given(st.lists(st.tuples(lines, separators), max_size=12))
def test_careless_users_files_never_show_a_password(parts):
    data = "".join(line + sep for line, sep in parts).encode("utf-8", "surrogatepass")
    try:
        users = parse_users_file(data, "users = 'u.txt'")
    except ConfigError as exc:
        text = _one_line(exc)
        assert MARK not in text and text.startswith("users = 'u.txt'"), text
        return
    _valid(users)


#: Printable text with inner spaces.
_plain = st.characters(blacklist_categories=("C", "Zl", "Zp", "Zs"), blacklist_characters=MARK) | st.just(" ")


@given(st.dictionaries(st.text(st.characters(blacklist_categories=("C", "Zl", "Zp", "Zs"),
                                             blacklist_characters=":#" + MARK), min_size=1, max_size=10),
                       st.builds(lambda a, b: (a + MARK + b).strip(), st.text(_plain, max_size=8),
                                 st.text(_plain, max_size=8)), min_size=1, max_size=6),
       st.sampled_from(["\n", "\r\n"]))
def test_a_well_formed_file_reads_back_exactly(users, newline):
    data = ("# users" + newline + newline.join(f"{n}:{p}" for n, p in users.items()) + newline).encode()
    assert parse_users_file(data) == {name: Account("operator", password, False) for name, password in users.items()}


@given(st.text(max_size=200).filter(lambda t: "\x00" not in t))  # the environment holds no NUL
@example("a:b,a:c")
@example("a:\udcff")  # an undecodable byte in the environment (surrogateescape)
def test_any_variable_gives_users_or_one_line(value):
    import os

    os.environ["MOLDOSC_OPCUA_USERS"] = value
    try:
        users = load_users(None)
    except ConfigError as exc:
        _one_line(exc)
        assert exc.key is None
        return
    finally:
        del os.environ["MOLDOSC_OPCUA_USERS"]
    _valid(users)


@given(st.lists(st.tuples(st.integers(1, 10**6), lines), max_size=8))
def test_entries_numbered_any_way_never_fail_otherwise(entries):
    try:
        _valid(parse_users(entries, "$V", "entry", None))
    except ConfigError as exc:
        assert MARK not in _one_line(exc)


# -- endpoints ------------------------------------------------------------------------------------

hosts = st.one_of(st.ip_addresses(v=4).map(str), st.ip_addresses(v=6).map(lambda a: f"[{a}]"),
                  st.sampled_from(["localhost", "LOCALHOST", "", "[]", "[::1", "::1", "host-name", "a..b"]),
                  st.text(max_size=20))
ports = st.one_of(st.integers(-10, 70000).map(str), st.sampled_from(["", "+1", "٥", "0x10", "1e3", "9" * 30]),
                  st.text(max_size=6))
endpoint_texts = st.one_of(st.builds(lambda h, p: f"{h}:{p}", hosts, ports),
                           st.builds(lambda s, h, p, path: f"{s}{h}:{p}{path}",
                                     st.sampled_from(["opc.tcp://", "OPC.TCP://", "http://", "opc.tcp:/", ""]),
                                     hosts, ports, st.sampled_from(["", "/", "/moldosc/", "/a b", "?q", "#f"])),
                           st.text(max_size=60))


def _check_endpoint(endpoint, text, allow_remote):
    assert 1 <= endpoint.port <= 65535 and endpoint.text == text
    assert endpoint.loopback or allow_remote
    if endpoint.key == "udp" or ":" in endpoint.host:
        address = ipaddress.ip_address(endpoint.host)  # what the loop binds is an IP address
        assert endpoint.loopback == (getattr(address, "ipv4_mapped", None) or address).is_loopback


@given(endpoint_texts, st.booleans())
@example("127.0.0.1:5005", False)
@example("[::ffff:127.0.0.1]:5005", False)
def test_any_udp_text_gives_an_endpoint_or_one_line(text, allow_remote):
    try:
        endpoint = parse_udp(text, allow_remote=allow_remote)
    except ConfigError as exc:
        _one_line(exc)
        assert exc.key in ("udp", "allow_remote")
        return
    _check_endpoint(endpoint, text, allow_remote)
    assert parse_udp(endpoint.socket_address, allow_remote=allow_remote).port == endpoint.port


@given(endpoint_texts, st.booleans())
@example("opc.tcp://127.0.0.1:4840/moldosc/", False)
@example("opc.tcp://user:pw§@127.0.0.1:4840/", True)
def test_any_opcua_text_gives_an_endpoint_or_one_line(text, allow_remote):
    try:
        endpoint = parse_opcua(text, allow_remote=allow_remote)
    except ConfigError as exc:
        message = _one_line(exc)
        assert exc.key in ("endpoint", "allow_remote")
        if "@" in text.partition("://")[2].partition("/")[0]:
            assert MARK not in message, "what stands before @ may be a password"
        return
    _check_endpoint(endpoint, text, allow_remote)
    assert text.lower().startswith("opc.tcp://")


@given(st.ip_addresses(), st.integers(1, 65535))
def test_every_address_and_port_parses_back(address, port):
    host = f"[{address}]" if address.version == 6 else str(address)
    mapped = getattr(address, "ipv4_mapped", None)
    plain = mapped or address
    if plain.is_multicast or str(plain) == "255.255.255.255":
        with pytest.raises(ConfigError):
            parse_udp(f"{host}:{port}", allow_remote=True)
        return
    endpoint = parse_udp(f"{host}:{port}", allow_remote=True)
    assert (ipaddress.ip_address(endpoint.host), endpoint.port) == (address, port)
    assert endpoint.loopback == plain.is_loopback
    assert parse_opcua(f"opc.tcp://{host}:{port}/", allow_remote=True).port == port
