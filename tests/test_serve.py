"""The real-time loop and its UDP fast path, on loopback, bounded in time:
a P controller in another process-like client closing a 1 kHz loop, fuzzed
packets, the watchdog, the recording."""

import json
import os
import random
import socket
import time

import numpy as np
import pytest

from moldosc.config import load_preset
from moldosc.engine import core_simulation
from moldosc.errors import ConfigError
from moldosc.serve.server import COMMAND_FORMAT, MEASUREMENT_FORMAT, start_session, status_line

TESTBED = load_preset("nucor-testbed")


def _command(seq, u):
    return COMMAND_FORMAT.pack(b"MOSC", 1, 1, 0, seq, 0, u)


def _client(session):
    host, port = session.realtime.udp_address.split(":")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.5)
    return s, (host, int(port))


def _p_loop(seconds, rate=1000.0):
    """A P controller over UDP (the authenticated protocol, version 3): answer each measurement with
    u = K (r(t) − x_p)."""
    import secrets

    from moldosc.serve.packets import Controller

    key = secrets.token_bytes(32)
    session = start_session(TESTBED, "external", rate, udp="127.0.0.1:0", record=True, udp_key=key)
    s, addr = _client(session)
    controller, lost_replies = Controller(s, addr, key), 0
    controller.send(0.0)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            m = controller.receive()
        except TimeoutError:
            lost_replies += 1
            continue
        controller.send(0.6 * (3e-3 * np.sin(2 * np.pi * 4.6 * m["t"]) - m["x_p"]))
    status = session.stop()
    return session, status, lost_replies


def _replay(session, recording):
    """The same commands through an offline copy of the plant: the real-time
    loop must not have changed the physics."""
    sim = core_simulation(session.spec)
    xs = []
    for u in recording[8]:
        sim.set_command(float(u))
        xs.append(sim.step()["piston"])
    return np.array(xs)


def _check_p_loop(seconds):
    session, status, lost = _p_loop(seconds)
    print(f"\nUDP P loop at 1 kHz for {seconds} s: {status['steps']} steps, {status['late_steps']} late "
          f"(> 0.1 ms), p99.9 lateness {1e6 * status['lateness_p999_s']:.0f} µs, worst "
          f"{1e6 * status['lateness_worst_s']:.0f} µs, steps without a fresh command "
          f"{status['steps_without_command']}, packets {status['packets']}, replies lost {lost}")
    steps = status["steps"]
    assert steps >= 0.95 * seconds * 1000  # the clock was not slowed
    p = status["packets"]
    # The controller was connected throughout (every measurement answered, some maybe late).
    assert p["applied"] > 0.5 * steps and p["malformed"] == p["stale"] == p["truncated"] == 0
    recording = session.realtime.take_recording()
    assert recording.shape[1] == steps
    np.testing.assert_allclose(_replay(session, recording), recording[2], atol=1e-15)
    # The loop tracks the reference as the internal P controller does.
    tail = recording[:, recording[0] > recording[0][-1] - 1.0]
    assert np.max(np.abs(tail[2] - tail[1])) < 1.5e-3
    return status


def test_udp_p_loop_at_1_khz():
    # Timing statistics are printed, not asserted (this machine is shared and noisy).
    _check_p_loop(3.0)


@pytest.mark.slow
def test_a_udp_controller_in_another_process_reproduces_the_testbed_case(tmp_path):
    """`moldosc serve` in its own process for 14 s at 1 kHz, this test as the
    controller: the testbed case's harmonics match the offline P run at 1 kHz."""
    import json
    import subprocess
    import sys

    from moldosc.analysis.summary import summarize
    from moldosc.simulate import simulate

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    record = tmp_path / "served.h5"
    server = subprocess.Popen([sys.executable, "-m", "moldosc.cli", "serve", "nucor-testbed", "--udp",
                               f"127.0.0.1:{port}", "--udp-insecure-no-auth", "--duration", "14", "--record",
                               str(record), "--json"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(0.2)
        seq, heard = 1, False
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and server.poll() is None:
            if not heard:
                s.sendto(_command(seq, 0.0), ("127.0.0.1", port))
            try:
                data, _ = s.recvfrom(256)
            except TimeoutError:
                continue
            heard = True
            t, x_p = MEASUREMENT_FORMAT.unpack(data)[6:8]
            seq += 1
            s.sendto(_command(seq, 0.6 * (3e-3 * np.sin(2 * np.pi * 4.6 * t) - x_p)), ("127.0.0.1", port))
        out, err = server.communicate(timeout=30)
    finally:
        server.kill()
    assert server.returncode == 0, err[-2000:]
    status = json.loads(out)
    import h5py

    with h5py.File(record) as f:
        signals = {name: f[f"signals/{name}"][()] for name in ("time", "piston", "mold", "mold_velocity")}
    signals["piston_velocity"] = np.gradient(signals["piston"], 1e-3)
    served = summarize(signals, 4.6, 0.02)
    offline_plant = TESTBED.with_section("operation", controller="p", control_rate=1000.0)
    offline = simulate(offline_plant, float(signals["time"][-1]) + 1e-3)
    reference = summarize(offline.signals, 4.6, 0.02)
    print(f"\nUDP controller in another process, 1 kHz: {status['steps']} steps, {status['late_steps']} late "
          f"(> 0.1 ms), lateness p99.9 {1e6 * status['lateness_p999_s']:.0f} µs, worst "
          f"{1e6 * status['lateness_worst_s']:.0f} µs, steps without a fresh command "
          f"{status['steps_without_command']}; mold 9.2 Hz {1e3 * served.mold.position.amplitude(2):.4f} mm "
          f"served vs {1e3 * reference.mold.position.amplitude(2):.4f} mm offline")
    for order in (1, 2):
        for sig in ("piston", "mold"):
            a = getattr(served, sig).position.amplitude(order)
            b = getattr(reference, sig).position.amplitude(order)
            assert a == pytest.approx(b, rel=0.02), (sig, order)
    assert status["packets"]["malformed"] == 0 and status["steps"] >= 13900


def test_fuzzed_packets_are_counted_and_ignored():
    session = start_session(TESTBED, "external", 1000.0, udp="127.0.0.1:0", udp_insecure=True)
    s, addr = _client(session)
    rng = random.Random(3)
    s.sendto(_command(10, 1e-5), addr)
    sent = {"truncated": 0, "malformed": 0, "out_of_range": 0, "duplicate": 0, "stale": 0}
    def drained(count):
        # The loop reads what has arrived at each step; pace the sender so the socket's buffer (~250 such
        # datagrams) never overflows while a busy machine keeps the loop from running.
        deadline = time.monotonic() + 20.0
        while session.status()["packets"]["received"] < count and time.monotonic() < deadline:
            time.sleep(0.01)

    for i in range(400):
        if i % 50 == 0:
            drained(i + 1)
        kind = i % 5
        if kind == 0:
            s.sendto(bytes(rng.randrange(256) for _ in range(rng.choice([0, 1, 7, 23, 25, 80, 600]))), addr)
            sent["truncated"] += 1
        elif kind == 1:
            bad = bytearray(_command(11, 0.0))
            bad[rng.randrange(6)] ^= 0xFF
            s.sendto(bytes(bad), addr)
            sent["malformed"] += 1
        elif kind == 2:
            s.sendto(_command(11, rng.choice([5e-3, -1.0, 1e9])), addr)
            sent["out_of_range"] += 1
        elif kind == 3:
            s.sendto(_command(10, 0.0), addr)
            sent["duplicate"] += 1
        else:
            s.sendto(_command(rng.randrange(1, 10), 0.0), addr)
            sent["stale"] += 1
    s.sendto(_command(12, float("nan")), addr)
    sent["malformed"] += 1
    drained(402)
    time.sleep(0.2)
    status = session.stop()
    p = status["packets"]
    for key, count in sent.items():
        assert p[key] == count, (key, p)
    assert p["applied"] == 1 and status["steps"] > 100 and status["error"] is None


def test_watchdog_fires_on_silence_and_releases_on_commands():
    session = start_session(TESTBED, "external", 1000.0, udp="127.0.0.1:0", watchdog_s=0.02, udp_insecure=True)
    s, addr = _client(session)
    seq = 0

    def talk(seconds, u):
        nonlocal seq
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            seq += 1
            s.sendto(_command(seq, u), addr)
            time.sleep(0.002)

    talk(0.2, 2e-5)
    assert not session.status()["watchdog_tripped"]
    time.sleep(0.1)  # silent for 5× the watchdog time
    status = session.status()
    out = session.realtime.outputs()
    assert status["watchdog_tripped"] and status["watchdog_trips"] == 1
    # The safe position is the spool position that holds the load at rest, not the last command.
    holding = core_simulation(session.spec).step()
    assert out["command"] == pytest.approx(holding["command"], rel=1e-12)
    talk(0.1, 2e-5)
    status = session.stop()
    assert not status["watchdog_tripped"] and status["watchdog_trips"] == 1


def test_internal_controller_runs_and_records(tmp_path):
    session = start_session(TESTBED, "imc", 1000.0, record=True)
    time.sleep(0.5)
    status = session.stop()
    path = session.write_recording(tmp_path / "run.h5", status)
    import h5py

    with h5py.File(path) as f:
        t = f["signals/time"][()]
        assert f["signals/piston"].attrs["unit"] == "m" and t.size == status["steps"] > 400
    assert status["error"] is None and status["packets"]["received"] == 0


def test_remote_addresses_and_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="allow_remote"):
        start_session(TESTBED, "external", 1000.0, udp="0.0.0.0:5005")
    with pytest.raises(ConfigError, match="HOST:PORT"):
        start_session(TESTBED, "external", 1000.0, udp="localhost")
    # No plant steps in 0.2 µs: the measured step cost refuses this rate.
    with pytest.raises(ConfigError, match="rate_hz = 5e.06: one step takes"):
        start_session(TESTBED, "external", 5e6)


def test_a_stalled_server_resumes_without_applying_a_stale_command_for_long():
    """SIGSTOP the serving process for 2 s under a P controller over UDP (the controller goes on): on resume
    the loop did run 255 catch-up steps on one stale command and the piston hit its stroke. Now a stall
    beyond 0.1 s is not caught up (counted, with the time lost), the watchdog counts steps, and the session
    goes on under its controller."""
    import json
    import os
    import signal
    import subprocess
    import sys

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "moldosc.cli", "serve", "nucor-testbed", "--controller",
                             "external", "--udp", f"127.0.0.1:{port}", "--udp-insecure-no-auth", "--watchdog", "0.05",
                             "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.01)
    addr, seq = ("127.0.0.1", port), 1

    def control(seconds):
        nonlocal seq
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            seq += 1
            try:
                data, _ = s.recvfrom(256)
                x_p = MEASUREMENT_FORMAT.unpack(data)[7]
            except (TimeoutError, ConnectionRefusedError):
                x_p = 0.0
            s.sendto(_command(seq, float(np.clip(0.6 * (0.0 - x_p), -1e-3, 1e-3))), addr)

    try:
        ready = time.monotonic() + 60
        # With --json the running lines go to standard error, standard output holding the final status alone.
        while time.monotonic() < ready and "UDP fast path" not in (line := proc.stderr.readline()) and line:
            pass
        control(1.0)
        proc.send_signal(signal.SIGSTOP)
        control(2.0)  # packets pile up in the socket; no step is taken
        proc.send_signal(signal.SIGCONT)
        control(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        s.close()
    assert proc.returncode == 0, err
    status = json.loads(out)
    assert status["error"] is None, status["error"]
    assert status["stalls"] >= 1 and 1.5 < status["stalled_s"] < 3.0, status


def test_reset_forgets_the_sequence_so_a_restarted_controller_is_heard():
    session = start_session(TESTBED, "external", 1000.0, udp="127.0.0.1:0", udp_insecure=True)
    s, addr = _client(session)

    def applied_after(packet):
        before = session.status()["packets"]["received"]
        s.sendto(packet, addr)
        deadline = time.monotonic() + 10
        while session.status()["packets"]["received"] == before and time.monotonic() < deadline:
            time.sleep(0.005)
        return session.status()["packets"]["applied"]

    try:
        assert applied_after(_command(1000, 1e-5)) == 1
        assert applied_after(_command(1, 1e-5)) == 1, "stale while the plant runs on"
        session.realtime.reset()
        time.sleep(0.05)
        assert applied_after(_command(1, 1e-5)) == 2, "after Reset the controller starts again at 1"
    finally:
        session.stop()


def _applied(session, before, count=1):
    """Wait until the loop has read ``count`` more packets than ``before``; the packet counts then."""
    deadline = time.monotonic() + 10
    while session.status()["packets"]["received"] < before + count and time.monotonic() < deadline:
        time.sleep(0.005)
    return session.status()["packets"]


def test_with_a_key_only_the_controller_that_holds_it_commands_the_valve(tmp_path):
    """Before, a second local process sent packets with sequence 2³⁰: the real controller's next 2420 packets
    were stale and the piston went onto its end stop. With a key (version 3, HMAC-SHA256 over the plant's
    nonce): unsigned or wrongly signed packets are counted and ignored (and get no answer: no reflector);
    a restarted controller's hello is welcomed with the nonce and the sequence to go on from; an allow-list
    drops other senders."""
    import secrets
    import subprocess
    import sys

    from moldosc.serve.packets import Controller, decode_measurement

    key = secrets.token_bytes(32)
    session = start_session(TESTBED, "external", 1000.0, udp="127.0.0.1:0", udp_key=key, watchdog_s=1.0)
    try:
        sock, addr = _client(session)
        controller = Controller(sock, addr, key)
        nonce = controller.hello()
        for _ in range(3):
            controller.send(1e-5)
        reply = controller.receive()
        assert reply["nonce"] == nonce and reply["acknowledged"] >= 1
        with pytest.raises(ValueError):
            decode_measurement(sock.recvfrom(256)[0], secrets.token_bytes(32))
        # The intruder, another local process: version 1 with a sequence far ahead, a guessed key, an unsigned
        # hello; nothing of it is applied or answered.
        before = session.status()["packets"]["received"]
        intrusion = subprocess.run([sys.executable, "-c", f"""
import secrets, socket
from moldosc.serve.packets import encode_command, encode_hello
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.settimeout(0.3)
addr = {addr!r}
s.sendto(encode_command(2**30, -1e-3), addr)
s.sendto(encode_command(2**30, -1e-3, secrets.token_bytes(32), {nonce}), addr)
s.sendto(encode_hello(secrets.token_bytes(32), 5), addr)
try:
    s.recvfrom(512)
except TimeoutError:
    print("no answer")
"""], capture_output=True, text=True, timeout=60)
        assert intrusion.stdout.strip() == "no answer", intrusion.stderr  # it is sent nothing back
        counts = _applied(session, before, 3)
        assert counts["unauthenticated"] == 3 and counts["applied"] == 3
        # The controller goes on at once (nothing it sends is stale), and the command is its own.
        for _ in range(5):
            controller.send(2e-5)
        counts = _applied(session, before + 3, 5)
        assert counts["applied"] == 8 and counts["stale"] == 0
        assert session.realtime.outputs()["command"] == pytest.approx(2e-5)
        assert session.status()["end_stop_steps"] == 0  # before, the intruder drove the piston onto its stop
        # The controller restarts: its hello is welcomed with the nonce and the last sequence applied, and it
        # goes on from there.
        restarted = Controller(sock, addr, key)
        assert restarted.hello() == nonce and restarted.sequence == controller.sequence
        hellos = session.status()["packets"]["hellos"]  # a loaded machine may have needed a second try
        restarted.send(3e-5)
        counts = _applied(session, before + 8 + hellos - 1, 1)
        deadline = time.monotonic() + 10
        while counts["applied"] < 9 and time.monotonic() < deadline:
            time.sleep(0.005)
            counts = session.status()["packets"]
        assert counts["applied"] == 9 and counts["stale"] == 0 and counts["hellos"] == hellos >= 2
        assert counts["kernel_drops"] == 0  # the kernel's count for the socket (/proc/net/udp)
        assert session.realtime.outputs()["command"] == pytest.approx(3e-5)
    finally:
        session.stop()
    fenced = start_session(TESTBED, "external", 1000.0, udp="127.0.0.1:0", udp_allow=("127.0.0.2",), udp_insecure=True)
    try:
        s, addr = _client(fenced)
        s.sendto(_command(1, 1e-5), addr)
        counts = _applied(fenced, 0)
        assert counts["not_allowed"] == 1 and counts["applied"] == 0
    finally:
        fenced.stop()


def test_packets_recorded_in_an_earlier_run_are_refused_after_a_restart_or_a_reset():
    """Before, the plant remembered replaced sessions only while it ran: the packets of an earlier run,
    replayed after a restart, were applied (1152 of them) and locked the real controller out. Each run and
    each reset draws a nonce that every packet's MAC covers: another run's packets are stale."""
    import secrets

    from moldosc.serve.packets import Controller

    key = secrets.token_bytes(32)

    def run(replay=()):
        session = start_session(TESTBED, "external", 1000.0, udp="127.0.0.1:0", udp_key=key, watchdog_s=1.0)
        try:
            sock, addr = _client(session)
            before = session.status()["packets"]["received"]
            for packet in replay:
                sock.sendto(packet, addr)
            replayed = _applied(session, before, len(replay))
            commands = sum(p[5] == 1 for p in replay)  # the hellos among them are answered, harmlessly
            sent: list[bytes] = []

            class Recorded:  # the socket, every datagram it sends kept (a capture on the wire)
                def sendto(self, data, to):
                    sent.append(bytes(data))
                    return sock.sendto(data, to)

                def recvfrom(self, size):
                    return sock.recvfrom(size)

                def gettimeout(self):
                    return sock.gettimeout()

            controller = Controller(Recorded(), addr, key)  # type: ignore[arg-type]
            controller.hello()
            for _ in range(20):
                controller.send(1e-5)
            counts = _applied(session, before + len(replay) + 1, 20)
            assert counts["applied"] == 20 and counts["stale"] == commands, counts
            # A reset draws a new nonce: what was sent before it is stale, the controller follows the nonce.
            session.realtime.reset()
            time.sleep(0.05)
            for packet in sent[1:6]:
                sock.sendto(packet, addr)
            after = _applied(session, before + len(replay) + 21, 5)
            assert after["stale"] == commands + 5 and after["applied"] == 20
            old, deadline = controller.nonce, time.monotonic() + 10
            while controller.receive()["nonce"] == old and time.monotonic() < deadline:
                pass
            assert controller.nonce != old
            controller.send(2e-5)
            assert _applied(session, before + len(replay) + 26)["applied"] == 21
            return replayed, sent
        finally:
            session.stop()

    _, recorded = run()
    replayed, _ = run(recorded)
    assert replayed["applied"] == 0 and replayed["stale"] == len(recorded) - 1 == 21


def test_the_fast_path_is_authenticated_unless_an_insecure_flag_says_otherwise_on_loopback(capsys):
    """Before, `--udp 127.0.0.1:PORT` without a key took unauthenticated packets from any local process."""
    from moldosc.cli import main

    with pytest.raises(ConfigError, match="needs authenticated packets: give --udp-key FILE .* "
                                          "--udp-insecure-no-auth"):
        start_session(TESTBED, "external", 1000.0, udp="127.0.0.1:0", running=False)
    with pytest.raises(ConfigError, match="beyond loopback needs authenticated packets"):
        start_session(TESTBED, "external", 1000.0, udp="0.0.0.0:0", allow_remote=True, udp_insecure=True,
                      running=False)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    argv = ["serve", "nucor-testbed", "--udp", f"127.0.0.1:{port}", "--duration", "0.05"]
    assert main(argv) == 2
    assert "needs authenticated packets" in capsys.readouterr().err
    assert main([*argv, "--udp-insecure-no-auth", "--json"]) == 0
    assert "WARNING: --udp-insecure-no-auth" in capsys.readouterr().err
    assert main(["serve", "nucor-testbed", "--controller", "p", "--udp-insecure-no-auth", "--duration", "1"]) == 2
    assert "--udp-insecure-no-auth applies to the UDP fast path" in capsys.readouterr().err


def test_a_key_file_is_made_private_and_a_remote_fast_path_needs_one(tmp_path, capsys):
    from moldosc.cli import main
    from moldosc.serve.packets import load_key

    path = tmp_path / "udp.key"
    assert main(["udpkey", str(path)]) == 0
    assert os.stat(path).st_mode & 0o777 == 0o600 and len(load_key(path)) == 32
    assert main(["udpkey", str(path)]) == 2 and "a key is not replaced" in capsys.readouterr().err
    nested = tmp_path / "keys" / "plant" / "udp.key"  # missing folders made, as every output's are
    assert main(["udpkey", str(nested)]) == 0 and os.stat(nested).st_mode & 0o777 == 0o600
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    os.chmod(path, 0o644)
    assert main(["serve", "nucor-testbed", "--udp", f"127.0.0.1:{port}", "--udp-key", str(path), "--duration",
                 "1"]) == 2
    assert "others can read it (mode 644)" in capsys.readouterr().err
    assert main(["serve", "nucor-testbed", "--udp", f"0.0.0.0:{port}", "--allow-remote", "--duration", "1"]) == 2
    assert "a UDP fast path beyond loopback needs authenticated packets: give --udp-key" in capsys.readouterr().err
    assert main(["serve", "nucor-testbed", "--controller", "p", "--udp-key", str(path), "--duration", "1"]) == 2
    assert "--udp-key applies to the UDP fast path" in capsys.readouterr().err


def test_a_recording_streams_to_disk_and_a_killed_server_keeps_all_but_its_last_second(tmp_path):
    """Before, the recording was held in memory and written at the end: a SIGKILL, a crash or a second signal
    lost it, and it was silently cut at 50 M samples. It is now appended every second to NAME.*.part.h5 (HDF5,
    SWMR, flushed) and renamed into place at the end."""
    import signal
    import subprocess
    import sys

    import h5py

    target = tmp_path / "run.h5"
    proc = subprocess.Popen([sys.executable, "-m", "moldosc.cli", "serve", "nucor-testbed", "--controller", "p",
                             "--duration", "30", "--record", str(target)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob("run.*.part.h5")) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(3.5)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    (part,) = tmp_path.glob("run.*.part.h5")
    assert not target.exists()
    # The writer died with the file open: a SWMR reader (and so `moldosc diagnose`) reads it to its last flush.
    with h5py.File(part, "r", swmr=True) as f:
        assert f["signals/piston"].attrs["unit"] == "m" and "spec" in f.attrs
    from moldosc.recordings import read_recording

    t = read_recording(part).get("time", "time")
    assert t.size >= 2000 and np.all(np.diff(t) > 0), t.size  # at least 2 s of the 3.5 kept at 1 kHz
    # The web view's replay and a rerun of its run specification read it too (h5py's "already open for write"
    # ended `view` before).
    from moldosc.engine import read_spec
    from moldosc.serve.web.sources import Recording

    replay = Recording.read(part)
    assert replay.plant.name == "nucor-testbed"
    assert read_spec(part).data["controller"]["kind"] == "p"


def test_a_recording_that_meets_a_full_disk_says_where_what_it_kept_is(tmp_path, monkeypatch):
    import h5py

    from moldosc.errors import OutputError
    from moldosc.serve.recording import RecordingStream

    class Loop:
        def __init__(self):
            self.calls = 0

        def take_recording(self):
            self.calls += 1
            return np.full((2, 100), float(self.calls))

    loop = Loop()
    stream = RecordingStream(tmp_path / "r.h5", loop, {"time": "s", "piston": "m"}, {"controller": "p"})
    stream._append()
    real = h5py.Dataset.resize

    def full(self, size):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(h5py.Dataset, "resize", full)
    with pytest.raises(OutputError, match=r"No space left on device; the samples written until then are in "
                                          r".*\.part\.h5"):
        stream.close({"steps": 300})
    monkeypatch.setattr(h5py.Dataset, "resize", real)
    (part,) = tmp_path.glob("r.*.part.h5")
    with h5py.File(part, "r") as f:
        assert f["signals/time"].shape == (100,)
    assert not (tmp_path / "r.h5").exists()


def test_a_controller_that_drives_the_piston_into_its_end_stop_sees_it_rest_there():
    """A command with a non-zero mean ended the session where the piston reached the stroke end. With the
    preset's end stops (on in serve: end_stops.model = "auto") the piston rests on the stop, the status says
    so, and the session goes on: the controller takes it back off the stop."""
    session = start_session(TESTBED, "external", 1000.0, watchdog_s=10.0)
    stops = TESTBED.end_stops
    assert session.spec.data["plant"]["end_stops"]["position_m"] == stops.position
    try:
        session.realtime.write_command(TESTBED.servo.spool_limit)
        deadline = time.monotonic() + 20
        while session.status()["sim_time_s"] < 1.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        status = session.status()
        piston = session.realtime.outputs()["piston"]
        assert status["error"] is None and status["running"], status
        assert status["on_end_stop"] == 1 and status["end_stop_steps"] > 0, status
        assert "ON END STOP (extended)" in status_line(status)
        # Pressed in by less than the servo's largest push allows, never through to the chamber end.
        assert stops.position < piston < TESTBED.servo.half_stroke
        session.realtime.write_command(-0.3 * TESTBED.servo.spool_limit)
        start = status["sim_time_s"]
        while session.status()["sim_time_s"] < start + 0.3 and time.monotonic() < deadline:
            time.sleep(0.05)
        status = session.status()
        assert status["on_end_stop"] == 0 and status["error"] is None, status
        assert session.realtime.outputs()["piston"] < stops.position - 1e-3
        assert "end stops:" in status_line(status)
    finally:
        session.stop()


def test_the_soak_counts_the_controllers_silences_per_watchdog_time(capsys):
    """`moldosc bench --soak`: the measurement the default watchdog is chosen from."""
    import json

    from moldosc.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--soak", "0.5"])
    assert exit_.value.code == 2 and "a soak lasts 1 … 7200 s" in capsys.readouterr().err
    assert main(["bench", "--soak", "2", "--fmu"]) == 2
    assert "--soak with --fmu" in capsys.readouterr().err
    assert main(["bench", "--soak", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["steps"] > 1000 and result["replies_lost"] == 0
    # Every silence ended by a command is in one bucket, and a longer watchdog trips no more often.
    assert sum(result["silences"]) <= result["steps"]
    lows = [low for low, _ in result["trips"].values()]
    assert lows == sorted(lows, reverse=True)
    longest_steps = round(result["longest_silence_s"] * result["rate_hz"])
    assert longest_steps == 0 or result["silences"][longest_steps.bit_length() - 1] >= 1


def test_a_stop_too_damped_for_the_rate_is_refused_by_its_cost_on_the_stop():
    """The rate check timed steps off the stops only; on a stop the modal step is refined, and a heavily
    damped contact made each 1 kHz step take 4 ms there (the loop fell seconds behind)."""
    damped = TESTBED.with_section("end_stops", damping=1e8)
    with pytest.raises(ConfigError, match="with the piston on an end stop .* end_stops.damping"):
        start_session(damped, "external", 1000.0, udp="127.0.0.1:0", running=False, udp_insecure=True)


def test_a_session_shorter_than_the_default_watchdog_takes_the_session_as_its_watchdog(capsys):
    from moldosc.cli import main

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    argv = ["serve", "nucor-testbed", "--udp", f"127.0.0.1:{port}", "--udp-insecure-no-auth", "--duration", "0.05"]
    assert main([*argv, "--json"]) == 0
    capsys.readouterr()
    assert main([*argv, "--watchdog", "0.2"]) == 2
    assert "longer than the session" in capsys.readouterr().err


def test_the_soak_never_counts_a_trip_for_a_watchdog_longer_than_the_longest_silence():
    from moldosc.benchmarks.soak import SoakResult

    # Silences of 4 steps (bucket 2) and one of 7 (bucket 2 too): the longest 7 ms at 1 kHz.
    result = SoakResult(10.0, 1000.0, 10000, 0, 0.0, 0.0, 0, 0.007, (0, 0, 3) + (0,) * 13, 0)
    assert result.trips(0.005) == (1, 3) and result.trips(0.004) == (3, 3)
    assert result.trips(0.008) == (0, 0) and result.trips(0.1) == (0, 0)


def _rising_share(t, r, start, periods, f):
    sel = (t >= start) & (t < start + periods / f)
    return float(np.mean(np.diff(r[sel]) > 0))


def test_the_served_waveform_changes_alpha_at_a_top_dead_centre_and_the_mold_tracking_law_follows():
    """The skewed waveform served with its mold-tracking law: α written while running takes over at the
    piston's next top dead centre (the piston rises for T(1−α)/2 before and after), the reference stays
    continuous in position and velocity there, and the loop keeps running."""
    plant = load_preset("nucor-testbed-nonsinusoidal")
    session = start_session(plant, "mold-tracking", 1000.0, record=True)
    try:
        time.sleep(2.5)
        session.realtime.set_waveform_alpha(0.35)
        with pytest.raises(ValueError, match="alpha 2: must be finite and within"):
            session.realtime.set_waveform_alpha(2.0)
        time.sleep(2.5)
    finally:
        status = session.stop()
    assert status["error"] is None
    t, r = session.realtime.take_recording()[:2]
    f = plant.operation.reference_frequency
    assert _rising_share(t, r, 0.5, 5, f) == pytest.approx((1 - 0.24) / 2, abs=0.01)
    assert _rising_share(t, r, t[-1] - 6 / f, 5, f) == pytest.approx((1 - 0.35) / 2, abs=0.01)
    # No jump of position or velocity anywhere: the largest change of the sampled slope is the one the
    # waveform has at its dead centres (its acceleration jumps there), not a step.
    slope = np.diff(r)
    dt = float(t[1] - t[0])
    top = 2 * np.pi * f * plant.operation.reference_amplitude / (1 - 0.35)  # the fastest piston stroke, m/s
    assert np.max(np.abs(slope)) <= 1.01 * top * dt
    assert np.max(np.abs(np.diff(slope))) <= 1.1 * top * (2 * np.pi * f / (1 - 0.35)) * dt * dt


def test_alpha_is_refused_where_the_served_waveform_is_not_skewed():
    session = start_session(load_preset("nucor-testbed"), "p", 1000.0, running=False)
    try:
        with pytest.raises(ValueError, match="the served waveform is sinusoidal"):
            session.realtime.set_waveform_alpha(0.2)
    finally:
        session.stop()


def test_serve_json_prints_the_status_alone_and_a_skewed_alpha_beyond_the_served_band_is_refused(capsys):
    from moldosc.cli import main

    assert main(["serve", "nucor-testbed", "--controller", "p", "--duration", "1.5", "--json"]) == 0
    captured = capsys.readouterr()
    status = json.loads(captured.out)
    assert status["steps"] > 0 and "serving nucor-testbed" in captured.err
    # α = 0.7 ± 0.1 is what an operator could set: at 0.8 the mold-tracking loop leaves its stroke offline.
    assert main(["serve", "nucor-testbed-nonsinusoidal", "--controller", "mold-tracking", "--duration", "1",
                 "--set", "operation.waveform.alpha=0.7"]) == 2
    err = capsys.readouterr().err
    assert "may be set to α = 0.8" in err and "end of its stroke" in err and err.count("\n") == 1
