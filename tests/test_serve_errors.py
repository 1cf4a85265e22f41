"""`moldosc serve`'s unhappy paths: every bad endpoint, users file, rate,
watchdog or duration ends in one line on stderr naming the flag and the value,
exit status 2, before the plant is built or anything listens."""

import errno
import os
import socket

import pytest

import moldosc.serve.endpoints as endpoints
import moldosc.serve.server as server
from moldosc.cli import main
from moldosc.errors import ConfigError
from moldosc.serve.endpoints import check_endpoints, parse_opcua, parse_udp
from moldosc.serve.users import USERS_FILE_LIMIT, Account, load_users, parse_users_file

SERVE = ["serve", "nucor-testbed"]


def _refusal(capsys, argv, *needles):
    """Run ``moldosc serve …``: exit 2 and one line holding every needle."""
    assert main([*SERVE, *argv]) == 2, argv
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith("moldosc serve: error: "), lines
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture
def nothing_built(monkeypatch):
    """Fail the test if the plant is prepared: the refusal must come first."""
    def built(*args, **kwargs):
        raise AssertionError("the plant was built before the refusal")

    monkeypatch.setattr(server, "prepare", built)
    monkeypatch.setattr("moldosc.cli.serve.plant_of", built)


#: --udp values that are not HOST:PORT, with what the message must say.
BAD_UDP = [
    ("127.0.0.1", "expected HOST:PORT"),
    ("127.0.0.1:", "no port"),
    (":5005", "no host"),
    ("127.0.0.1:0", "outside 1 to 65535"),
    ("127.0.0.1:65536", "outside 1 to 65535"),
    ("127.0.0.1:-1", "not a number from 1 to 65535"),
    ("127.0.0.1:abc", "not a number from 1 to 65535"),
    ("127.0.0.1:+5005", "not a number"),
    ("127.0.0.1:٥٠٠٥", "not a number"),  # Arabic-Indic digits: int() would take them
    ("127.0.0.1:" + "9" * 5000, "outside 1 to 65535"),  # int() would refuse so many digits
    ("::1:5005", "in brackets"),
    ("[::1]", "expected HOST:PORT"),
    ("[::1:5005", "unbalanced brackets"),
    ("[]:5005", "is not an IPv6 address"),
    ("[127.0.0.1]:5005", "is not an IPv6 address"),
    ("[fe80::1%eth0]:5005", "scoped IPv6"),
    ("myhost:5005", "is not an IP address"),
    ("127.1:5005", "is not an IP address"),
    ("256.0.0.1:5005", "is not an IP address"),
    ("224.0.0.1:5005", "multicast"),
    ("udp://127.0.0.1:5005", "takes no scheme"),
    ("a:b:5005", "is not an IP address"),
    (" 127.0.0.1:5005", "spaces"),
    ("", "give HOST:PORT"),
]

#: --opcua values that are not opc.tcp://HOST:PORT/PATH.
BAD_OPCUA = [
    ("opc.tcp://127.0.0.1:abc/", "not a number"),
    ("opc.tcp://127.0.0.1:0/", "outside 1 to 65535"),
    ("opc.tcp://127.0.0.1:65536/", "outside 1 to 65535"),
    ("opc.tcp://127.0.0.1/moldosc/", "no port"),
    ("opc.tcp://127.0.0.1", "no port"),
    ("opc.tcp://:4840/", "no host"),
    ("opc.tcp://[::1/", "unbalanced brackets"),
    ("opc.tcp://::1:4840/", "in brackets"),
    ("http://127.0.0.1:4840/", "expected opc.tcp://HOST:PORT/PATH"),
    ("127.0.0.1:4840", "expected opc.tcp://HOST:PORT/PATH"),
    ("garbage", "expected opc.tcp://HOST:PORT/PATH"),
    ("opc.tcp://127.0.0.1:4840/a b", "without spaces"),
    ("opc.tcp://127.0.0.1:4840/?x=1", "no query"),
    ("opc.tcp://user:secret@127.0.0.1:4840/", "do not go in the endpoint"),
    ("opc.tcp://-bad-.example:4840/", "is not an IP address, localhost or a host name"),
]


@pytest.mark.parametrize("value, why", BAD_UDP, ids=[v[:24] or "(empty)" for v, _ in BAD_UDP])
def test_a_malformed_udp_endpoint_is_one_line_before_anything_is_built(capsys, nothing_built, value, why):
    line = _refusal(capsys, ["--udp", value], "--udp: udp = ", why)
    assert len(line) < 300, "an echoed value is cut"


@pytest.mark.parametrize("value, why", BAD_OPCUA, ids=[v[:30] for v, _ in BAD_OPCUA])
def test_a_malformed_opcua_endpoint_is_one_line_before_anything_is_built(capsys, nothing_built, tmp_path, value,
                                                                          why):
    users = tmp_path / "users"
    users.write_text("operator:a long passphrase\n")
    line = _refusal(capsys, ["--opcua", value, "--users", str(users)], "--opcua: endpoint", why)
    assert "passphrase" not in line and "secret" not in line


@pytest.mark.parametrize("argv", [["--udp", "0.0.0.0:5005"], ["--udp", "[::]:5005"], ["--udp", "10.1.2.3:5005"],
                                  ["--opcua", "opc.tcp://0.0.0.0:4840/"], ["--opcua", "opc.tcp://plc-gw:4840/"]])
def test_beyond_loopback_only_with_allow_remote(capsys, nothing_built, argv):
    _refusal(capsys, argv, "--allow-remote: ", "listens beyond this machine")


def test_an_address_that_is_not_this_machines_is_refused_with_allow_remote(capsys, nothing_built):
    # 192.0.2.0/24 is TEST-NET-1 (RFC 5737): never a local address.
    _refusal(capsys, ["--udp", "192.0.2.1:5005", "--allow-remote"], "--udp: udp = '192.0.2.1:5005'",
             "not an address of this machine")
    _refusal(capsys, ["--opcua", "opc.tcp://192.0.2.1:4840/", "--allow-remote", "--allow-anonymous"],
             "--opcua: endpoint = ", "not an address of this machine")
    _refusal(capsys, ["--opcua", "opc.tcp://no-such-host.invalid:4840/", "--allow-remote", "--allow-anonymous"],
             "--opcua: ", "cannot resolve the host 'no-such-host.invalid'")


def test_a_port_in_use_is_refused_naming_flag_and_address(capsys, nothing_built):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        _refusal(capsys, ["--udp", f"127.0.0.1:{port}"], f"--udp: udp = '127.0.0.1:{port}'", "already in use")
    with socket.socket() as listening:
        listening.bind(("127.0.0.1", 0))
        listening.listen()
        port = listening.getsockname()[1]
        _refusal(capsys, ["--opcua", f"opc.tcp://localhost:{port}/", "--allow-anonymous"],
                 f"--opcua: endpoint = 'opc.tcp://localhost:{port}/'", "already in use")


def test_a_privileged_port_says_so(capsys, nothing_built, monkeypatch):
    # As root a port below 1024 binds; what a user without the privilege meets is played here.
    class Unprivileged(socket.socket):
        def bind(self, address):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(endpoints.socket, "socket", Unprivileged)
    _refusal(capsys, ["--udp", "127.0.0.1:80"], "--udp: udp = '127.0.0.1:80'", "privileged (below 1024)",
             "1024 to 65535")


def test_a_port_taken_after_the_check_is_still_one_error(monkeypatch, testbed):
    """The check releases the port before the loop binds it: if it is taken
    meanwhile, the loop's failure is reported as the check reports it."""
    monkeypatch.setattr(server, "check_endpoints", lambda udp, opcua, allow_remote, any_port: (parse_udp(udp), None))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match="already in use") as refused:
            server.start_session(testbed, "external", 1000.0, udp=f"127.0.0.1:{port}", udp_insecure=True)
    assert refused.value.key == "udp"


def test_good_endpoints_parse_to_what_the_listeners_bind():
    assert parse_udp("localhost:5005").socket_address == "127.0.0.1:5005"
    assert parse_udp("[::1]:5005").socket_address == "[::1]:5005"
    assert parse_udp("127.0.0.1:0", any_port=True).port == 0
    remote = parse_udp("0.0.0.0:5005", allow_remote=True)
    assert not remote.loopback and remote.socket_address == "0.0.0.0:5005"
    e = parse_opcua("OPC.TCP://[::1]:4840/moldosc/")
    assert (e.host, e.port, e.path, e.loopback) == ("::1", 4840, "/moldosc/", True)
    assert check_endpoints("127.0.0.1:0", None, any_port=True)[0].port == 0


#: Times that do not fit together, with what the message must say.
BAD_TIMES = [
    (["--controller", "p", "--rate", "5"], "--rate: rate_hz = 5: must be at least 10 Hz"),
    (["--udp", "127.0.0.1:5005", "--rate", "20", "--watchdog", "0.01"],
     "--watchdog: watchdog_s = 0.01: at rate_hz = 20 the loop looks for commands once a step (0.05 s)"),
    (["--udp", "127.0.0.1:5005", "--watchdog", "30", "--duration", "10"],
     "--watchdog: watchdog_s = 30 s is longer than the session (duration = 10 s)"),
    (["--controller", "p", "--duration", "1e-9"], "--duration: duration = 1e-09: must be at least one step (0.001 s"),
    # The recording streams to disk: its bound is the disk's (7.2 TB for 10⁸ s at 1 kHz).
    (["--controller", "p", "--duration", "1e8", "--record", "r.h5"],
     "--record: the file of a recording of 1e+08 s at rate_hz = 1000 needs up to"),
]


@pytest.mark.parametrize("argv, message", BAD_TIMES, ids=[" ".join(a) for a, _ in BAD_TIMES])
def test_times_that_do_not_fit_together_are_refused_before_anything_is_built(capsys, nothing_built, tmp_path,
                                                                              monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    _refusal(capsys, argv, message)
    assert not list(tmp_path.iterdir())


def test_a_rate_beyond_what_a_step_costs_names_the_measured_limit(capsys):
    line = _refusal(capsys, ["--controller", "p", "--rate", "5e6"], "--rate: rate_hz = 5e+06: one step takes",
                    "µs for the plant", "keeps time up to about")
    assert "UDP" not in line
    # With the fast path its packets count too.
    _refusal(capsys, ["--udp", "127.0.0.1:5005", "--udp-insecure-no-auth", "--rate", "5e6"], "µs for its UDP packets")


def test_a_rate_at_which_the_internal_loop_fails_is_refused_before_it_starts(capsys):
    # The P loop of the testbed at 10 Hz leaves the stroke within a second, offline.
    _refusal(capsys, ["--controller", "p", "--rate", "10"], "--rate: rate_hz = 10: run offline at this rate",
             "end of its stroke")


@pytest.mark.parametrize("argv, message", [
    (["--controller", "p", "--users", "u.txt"], "--users applies to the OPC UA server"),
    (["--controller", "p", "--cert-dir", "certs"], "--cert-dir applies to the OPC UA server"),
    (["--controller", "p", "--allow-anonymous"], "--allow-anonymous applies to the OPC UA server"),
    (["--udp", "127.0.0.1:5005", "--allow-insecure"], "--allow-insecure applies to the OPC UA server"),
    (["--controller", "p", "--allow-remote"], "--allow-remote applies to --udp / --opcua"),
    (["--controller", "imc", "--watchdog", "1"], "--watchdog applies to --controller external"),
    ([], "--controller external (the default) takes the valve command from a controller over --udp or --opcua"),
])
def test_an_option_that_would_do_nothing_is_refused(capsys, nothing_built, argv, message):
    _refusal(capsys, argv, message)


# -- the users file -----------------------------------------------------------------------------------

SECRET = "s3cret-§-pass"

#: Users files that are not user:password text, with what the message must say.
BAD_USERS = [
    (f"alice:{SECRET}\nbob:x\nalice:y\n".encode(), "lines 1 and 3 name the same user: give each user once"),
    (b"\x00\x01\x02binary", "line 1 holds a NUL byte: this is a binary file"),
    (b"alice:pw\n\x89PNG\r\n\x1a\n", "line 2 is not UTF-8 text"),
    (b"alice:\xff\xfe\n", "line 1 is not UTF-8 text"),
    (f"\n# ops\n{SECRET}\n".encode(), "line 3 has no ':' after the user name"),
    (f":{SECRET}\n".encode(), "line 1: no user name before the ':'"),
    (b"alice:\n", "line 1: the password after the ':' is empty"),
    (b"alice:   \n", "line 1: the password after the ':' is empty"),
    (f"alice :{SECRET}\n".encode(), "line 1: the user name is followed by spaces"),
    (f"alice:{SECRET}\x07\n".encode(), "line 1 holds the control character U+0007"),
    (f"alice:{SECRET}\rbob:x\n".encode(), "line 1 holds the control character U+000D"),
    (f"alice:{SECRET}\u2028bob:x\n".encode(), "line 1 holds the control character U+2028"),
    (b"\n\n# only comments\n   \n", "holds no account"),
    (b"", "holds no account"),
    (b"alice:admin:$scrypt$ln=15,r=8,p=1$AAAAAAAAAAAAAAAAAAAAAA$AAAAAAAAAAAAAAAAAAAAAA\n",
     "line 1: role 'admin' is not one of viewer, operator"),
    (b"alice:viewer:$scrypt$ln=30,r=8,p=1$AAAAAAAAAAAAAAAAAAAAAA$AAAAAAAAAAAAAAAAAAAAAA\n",
     "line 1: the password key is malformed (scrypt ln = 30: allowed 10 to 20)"),
    (b"alice:viewer:$scrypt$ln=15,r=8,p=1$short$AAAAAAAAAAAAAAAAAAAAAA\n", "line 1: the password key is malformed"),
    (b"alice:viewer:$scrypt$ln=20,r=16,p=1$AAAAAAAAAAAAAAAAAAAAAA$AAAAAAAAAAAAAAAAAAAAAA\n",
     "take 2048 MiB a login; allowed 256 MiB"),
]


@pytest.mark.parametrize("data, message", BAD_USERS, ids=[repr(d[:16]) for d, _ in BAD_USERS])
def test_a_bad_users_file_is_one_line_naming_file_and_line_without_the_password(capsys, nothing_built, tmp_path,
                                                                                data, message):
    users = tmp_path / "users.txt"
    users.write_bytes(data)
    line = _refusal(capsys, ["--opcua", "opc.tcp://127.0.0.1:4840/", "--users", str(users)],
                    f"--users: users = '{users}'", message)
    assert SECRET not in line and "s3cret" not in line and "alice" not in line, "nothing of the file is shown"


def test_users_files_that_are_not_files(capsys, nothing_built, tmp_path):
    opcua = ["--opcua", "opc.tcp://127.0.0.1:4840/", "--users"]
    _refusal(capsys, [*opcua, str(tmp_path)], "is a directory, not a users file")
    _refusal(capsys, [*opcua, str(tmp_path / "missing")], "cannot read (No such file or directory)")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    _refusal(capsys, [*opcua, str(fifo)], "is not a regular file")  # refused, not waited on
    huge = tmp_path / "huge"
    with open(huge, "wb") as f:
        f.truncate(USERS_FILE_LIMIT + 1)
    _refusal(capsys, [*opcua, str(huge)], "is larger than 1 MiB")
    _refusal(capsys, [*opcua, str(tmp_path / "x\nsecond line")], "'" + str(tmp_path) + "/x\\nsecond line'")


def test_an_unreadable_users_file(capsys, nothing_built, tmp_path, monkeypatch):
    users = tmp_path / "users"
    users.write_text("alice:pw\n")
    users.chmod(0)
    if os.geteuid() == 0:  # root reads any file: what another user meets is played here
        import moldosc.serve.opcua as opcua

        real_open = os.open

        def refusing_open(path, *args, **kwargs):
            if os.fspath(path) == str(users):
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
            return real_open(path, *args, **kwargs)

        monkeypatch.setattr(opcua.os, "open", refusing_open)
    _refusal(capsys, ["--opcua", "opc.tcp://127.0.0.1:4840/", "--users", str(users)], "cannot read (Permission denied)")


def test_users_files_as_editors_write_them_are_read_as_before(tmp_path, monkeypatch):
    # CRLF line endings, a byte-order mark, comments (indented too), blank lines; a password keeps its
    # colons, inner spaces and a space after the colon, as it always has.
    data = "\ufeff# operators\r\n\r\nalice:one: two\r\n   # retired: carol\r\n  bob: x\t\r\n".encode()
    expected = {"alice": Account("operator", "one: two", False), "bob": Account("operator", " x", False)}
    assert parse_users_file(data) == expected
    f = tmp_path / "users"
    f.write_bytes(data)
    assert load_users(f) == expected
    monkeypatch.setenv("MOLDOSC_OPCUA_USERS", "carol:pw, dave:a:b ,")
    assert load_users(None) == {"carol": Account("operator", "pw", False), "dave": Account("operator", "a:b", False)}


@pytest.mark.parametrize("value, message", [
    ("carol:pw,carol:other", "$MOLDOSC_OPCUA_USERS: entries 1 and 2 name the same user"),
    (f"carol:pw,{SECRET}", "$MOLDOSC_OPCUA_USERS: entry 2 has no ':'"),
    ("carol:", "entry 1: the password after the ':' is empty"),
])
def test_the_users_variable_follows_the_same_rules(capsys, nothing_built, monkeypatch, value, message):
    monkeypatch.setenv("MOLDOSC_OPCUA_USERS", value)
    line = _refusal(capsys, ["--opcua", "opc.tcp://127.0.0.1:4840/"], message)
    assert SECRET not in line and "--users" not in line


def test_a_loop_that_fails_while_serving_exits_2_and_keeps_the_recording(capsys, tmp_path, monkeypatch):
    """The rate check runs the loop offline only so long: a failure after that
    is still one line and status 2, after the recording is written."""
    monkeypatch.setattr(server, "TIMING_STEPS", 3)  # too short to see the 10 Hz P loop leave the stroke
    record = tmp_path / "failed.h5"
    # Without end stops (the preset's serve on them): the 10 Hz loop would bang its stops and go on.
    assert main([*SERVE, "--controller", "p", "--rate", "10", "--duration", "3", "--record", str(record),
                 "--set", "end_stops.model=error"]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.splitlines()
    assert line.startswith("moldosc serve: error: the loop stopped: simulation stopped at t = ") and "stroke" in line
    import h5py

    with h5py.File(record) as f:
        assert 3 <= f["signals/time"].size <= 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["failed.h5"]


def test_the_login_guard_locks_out_doubles_and_forgives():
    from moldosc.serve.logins import ATTEMPTS, LOCKOUT_MAX_S, LOCKOUT_S, WINDOW_S, LoginGuard

    guard = LoginGuard()
    for k in range(ATTEMPTS - 1):
        guard.refused("alice", "10.0.0.1:5000", float(k))
    assert guard.locked_for("alice", "10.0.0.1:5000", 5.0) == 0
    guard.refused("alice", "10.0.0.9:1", 5.0)  # the fifth refusal of alice, from elsewhere
    assert guard.locked_for("alice", None, 5.0) == LOCKOUT_S and guard.locked_for(None, "10.0.0.9:1", 5.0) == 0
    guard.refused("alice", None, 6.0)  # trying while locked doubles the lockout
    assert guard.locked_for("alice", None, 6.0) == 2 * LOCKOUT_S
    for k in range(20):
        guard.refused("alice", None, 7.0 + k)
    assert guard.locked_for("alice", None, 26.0) == LOCKOUT_MAX_S  # from the last refusal, at 26 s
    # Refusals older than the window do not count; a success clears user and peer.
    guard.refused("bob", "p", 0.0)
    for k in range(ATTEMPTS - 1):
        guard.refused("bob", "p", WINDOW_S + 1 + k)
    assert guard.locked_for("bob", "p", WINDOW_S + 10) == 0
    guard.succeeded("bob", "p")
    assert guard.locked_for("bob", "p", WINDOW_S + 10) == 0


def test_a_spray_of_names_locks_a_remote_host_not_loopback_and_the_names_tracked_are_bounded(monkeypatch):
    """Before, HOST_ATTEMPTS wrong logins under distinct names locked the host out, loopback included (every
    local user: the operator locked out), and every name sprayed stayed in memory. Now the host lockout is for
    remote hosts, each name still locks after ATTEMPTS, and at most MAX_TRACKED names are kept (the oldest
    whose lockout is over forgotten first)."""
    from moldosc.serve import logins
    from moldosc.serve.logins import ATTEMPTS, HOST_ATTEMPTS, LoginGuard

    guard = LoginGuard()
    for k in range(HOST_ATTEMPTS + 2):
        guard.refused(f"sprayed{k}", "127.0.0.1:4000", 1.0)
        guard.refused(f"sprayed{k}", "[::1]:4000", 1.0)
        guard.refused(f"sprayed{k}", "10.0.0.7:4000", 1.0)
    assert guard.locked_for("operator", "127.0.0.1:5000", 2.0) == 0 and guard.locked_for("operator", "::1", 2.0) == 0
    assert guard.locked_for("operator", "10.0.0.7:5000", 2.0) > 0  # a remote host spraying names
    for _ in range(ATTEMPTS):
        guard.refused("viewer", "127.0.0.1:4001", 3.0)
    assert guard.locked_for("viewer", "127.0.0.1:4002", 3.0) > 0  # one account's guesses lock it on loopback
    monkeypatch.setattr(logins, "MAX_TRACKED", 50)
    guard = LoginGuard()
    for _ in range(ATTEMPTS):
        guard.refused("operator", "127.0.0.1:1", 0.0)
    for k in range(200):
        guard.refused(f"name{k}", "127.0.0.1:1", 1.0)
    assert len(guard._records) <= 50
    assert guard.locked_for("operator", "127.0.0.1:1", 2.0) > 0  # a live lockout outlasts the spray


def test_adduser_keeps_passwords_as_scrypt_keys_in_a_private_file(tmp_path, capsys, monkeypatch):
    """`moldosc opcua adduser FILE NAME --role R` (the password from standard input, never an argument): a
    file readable by its owner only, one name:role:$scrypt$ line per account, the other lines kept; a short
    password, a second account of one name, or a role the server does not know are refused; a users file
    others can write is refused by the server (they could add an operator)."""
    import io

    users = tmp_path / "users"

    def adduser(*argv, password="a long passphrase\n"):
        monkeypatch.setattr("sys.stdin", io.StringIO(password))
        try:
            return main(["opcua", "adduser", str(users), *argv])
        except SystemExit as exit_:
            return exit_.code

    users.write_text("# the plant's accounts\nlegacy:kept in clear\n")
    users.chmod(0o644)
    assert adduser("alice", "--role", "viewer") == 0 and "added alice (viewer)" in capsys.readouterr().out
    assert stat_mode(users) == 0o600
    lines = users.read_text().splitlines()
    assert lines[:2] == ["# the plant's accounts", "legacy:kept in clear"]
    assert lines[2].startswith("alice:viewer:$scrypt$ln=15,r=8,p=1$") and "passphrase" not in users.read_text()
    accounts = load_users(users)
    assert accounts["alice"].role == "viewer" and accounts["alice"].verifies("a long passphrase")
    assert not accounts["alice"].verifies("a long passphrasE") and accounts["legacy"].role == "operator"
    assert adduser("alice") == 2 and "already has the user 'alice'; give --replace" in capsys.readouterr().err
    assert adduser("alice", "--replace", password="another passphrase\n") == 0
    assert load_users(users)["alice"].role == "operator" and load_users(users)["alice"].verifies("another passphrase")
    assert adduser("bob", password="short\n") == 2 and "at least 10 characters" in capsys.readouterr().err
    assert adduser("bob", "--role", "admin") == 2
    assert "invalid choice: 'admin'" in capsys.readouterr().err
    assert adduser("bob", password="") == 2 and "no password" in capsys.readouterr().err
    assert sorted(load_users(users)) == ["alice", "legacy"]
    users.chmod(0o666)
    _refusal(capsys, ["--opcua", "opc.tcp://127.0.0.1:4840/", "--users", str(users)], "others can write it")


def stat_mode(path) -> int:
    return os.stat(path).st_mode & 0o777


def test_realtime_scheduling_is_applied_or_refused_with_what_it_needs(capsys, tmp_path):
    """`--realtime`: the loop's thread under SCHED_FIFO 50 (on `--cpu N`) with the memory locked, shown in the
    status; where the system does not allow it, one line saying what it needs (never a silent fallback)."""
    import shutil
    import subprocess
    import sys

    _refusal(capsys, ["--controller", "p", "--duration", "1", "--cpu", "0"], "--cpu applies with --realtime")
    _refusal(capsys, ["--controller", "p", "--duration", "1", "--realtime", "--cpu", "4096"],
             "cpu = 4096: must be a CPU of this machine")
    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        pytest.skip("needs root (to have the privilege) and setpriv (to run without it)")
    from moldosc.config import load_preset
    from moldosc.serve.server import start_session

    session = start_session(load_preset("nucor-testbed"), "p", 1000.0, realtime_priority=50, cpu=0)
    try:
        assert session.status()["scheduling"] == "SCHED_FIFO 50"
    finally:
        session.stop()
    command = [sys.executable, "-m", "moldosc.cli", "serve", "nucor-testbed", "--controller", "p", "--duration", "1",
               "--realtime"]
    run = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", *command],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path,
                         env={**os.environ, "HOME": str(tmp_path)})
    assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith("moldosc serve: error: --realtime: cannot lock the memory") or "SCHED_FIFO" in line, line
    assert "leave --realtime out" in line


def test_accepted_writes_are_audited_once_a_second_per_user_and_input_refusals_every_time():
    """A controller writing its command over OPC UA at 100 Hz must not fill the disk with one audit line a
    write; a refusal is always a line of its own."""
    from moldosc.serve.logins import ACCEPTED_WRITES_EVERY_S, WriteAudit

    lines, now = [], [0.0]
    audit = WriteAudit(lambda event, result, **kw: lines.append((event, result, kw["user"], kw["detail"])),
                       clock=lambda: now[0])
    for k in range(100):
        now[0] = k * 0.01
        audit.accepted("127.0.0.1:1", "op", "u", 1e-5 * k)
    audit.accepted("127.0.0.1:1", "vw", "u", 0.0)  # another user has lines of its own
    now[0] = ACCEPTED_WRITES_EVERY_S + 0.01
    audit.accepted("127.0.0.1:1", "op", "u", 2e-5)
    audit.refused("127.0.0.1:1", "op", "u", 0.5, "u = 0.5: allowed -0.001 … 0.001 m")
    audit.refused("127.0.0.1:1", "op", "u", "x", "String, not a Double")
    audit.accepted(None, "op", "u", 3e-5)  # the server's own write: not a client's
    assert lines == [("write", "accepted", "op", "u = 0.0"), ("write", "accepted", "vw", "u = 0.0"),
                     ("write", "accepted", "op", "u = 2e-05 (99 more accepted since the last line)"),
                     ("write", "refused", "op", "u = 0.5: allowed -0.001 … 0.001 m"),
                     ("write", "refused", "op", "u = 'x': String, not a Double")]


def test_events_anyone_can_cause_are_audited_once_a_second_per_host_with_a_count(tmp_path, monkeypatch):
    """A page opening WebSockets without a session, or a client repeating a request beyond a limit, must not
    fill the disk: one line per kind and host a second, the next saying how many were left out; other hosts
    and other kinds have lines of their own, and unthrottled events (logins) every one."""
    import json
    import time

    from moldosc.serve import logins

    monkeypatch.setattr(logins, "THROTTLE_S", 0.3)
    audit = logins.AuditLog(tmp_path / "audit.jsonl")
    for port in range(200):
        audit.record("web websocket", "refused", peer=f"10.0.0.1:{port}", detail="no session", throttle="no session")
    audit.record("web websocket", "refused", peer="10.0.0.2:1", detail="no session", throttle="no session")
    audit.record("web websocket", "refused", peer="10.0.0.1:1", detail="busy", throttle="busy")
    for _ in range(3):
        audit.record("login", "refused", peer="10.0.0.1:1", user="op")
    time.sleep(0.35)
    audit.record("web websocket", "refused", peer="10.0.0.1:7", detail="no session", throttle="no session")
    audit.close()
    lines = [json.loads(line) for line in (tmp_path / "audit.jsonl").read_text().splitlines()]
    assert [(e["peer"], e["event"], e.get("detail")) for e in lines] == [
        ("10.0.0.1:0", "web websocket", "no session"), ("10.0.0.2:1", "web websocket", "no session"),
        ("10.0.0.1:1", "web websocket", "busy")] + [("10.0.0.1:1", "login", None)] * 3 + [
        ("10.0.0.1:7", "web websocket", "no session (199 more like it left out)")]
