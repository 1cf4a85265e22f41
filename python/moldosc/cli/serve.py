"""The doors to production controllers: fmu export and serve."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from moldosc import stopping
from moldosc.cli.common import (
    CELLS_HELP,
    EXIT_USAGE,
    LAW_KINDS,
    cells,
    output_argument,
    plant_arguments,
    plant_of,
    positive_float,
    print_json,
    refuse_set_of_flag_keys,
    whole_number,
)
from moldosc.config import load_plant
from moldosc.errors import ConfigError
from moldosc.prepare import check_matched_overrides
from moldosc.serve.server import DEFAULT_WATCHDOG_S, REALTIME_PRIORITY
from moldosc.serve.users import ROLES
from moldosc.tables import CONTROLLER_KINDS, EXTERNAL_CONTROLLER


def cmd_fmu_export(args) -> None:
    from moldosc.fmu import export_fmu

    refuse_set_of_flag_keys(args, {"operation.controller": "--controller"})
    overrides = list(args.overrides) + ([f"discretization.n={args.n}"] if args.n is not None else [])
    plant = load_plant(args.preset, args.config, overrides)
    check_matched_overrides(plant, args.overrides)
    result = export_fmu(plant, args.controller, args.out, external_force=args.external_force)
    print(f"{result.path}: FMI 2.0 co-simulation FMU of {plant.name} (controller {result.controller}, "
          f"model identifier {result.model_identifier}, GUID {result.guid}, binaries {' and '.join(result.platforms)})")

def _new_password(name: str) -> str:
    """The password of a new account: asked twice at a terminal, else the first line of standard input (a
    script's pipe); never a command-line argument, which other users see in the process list."""
    if sys.stdin.isatty():
        import getpass

        first = getpass.getpass(f"password for {name}: ")
        if getpass.getpass("again: ") != first:
            raise ConfigError("the two passwords differ; nothing was written")
        return first
    line = sys.stdin.readline()
    if not line:
        raise ConfigError("no password: give it on standard input (one line), or run at a terminal to be asked")
    return line.removesuffix("\n").removesuffix("\r")


def cmd_opcua_adduser(args) -> None:
    from moldosc.serve.users import add_user

    replaced = add_user(args.file, args.name, args.role, _new_password(args.name), replace=args.replace)
    print(f"{args.file}: {'changed' if replaced else 'added'} {args.name} ({args.role}), the password kept as an "
          "scrypt key; the file is readable by you only")


def _addresses(text: str) -> list[str]:
    from moldosc.serve.server import allowed_address

    try:
        return [allowed_address(part) for part in text.split(",")]
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("udp_allow: ")) from None


def cmd_udpkey(args) -> None:
    from moldosc.serve.packets import new_key_file

    path = new_key_file(args.file)
    print(f"{path}: a new 32-byte key for `moldosc serve --udp-key {path}` and its controller (readable by you "
          "only; give the controller a copy over a channel you trust)")


def cmd_opcua_trust(args) -> None:
    from moldosc.serve.pki import PkiFolder

    summary = PkiFolder.of_server(args.cert_dir).trust(args.certificate)
    print(f"trusted {summary.subject} ({summary.uri or 'no URI'}), thumbprint {summary.thumbprint}, valid "
          f"{summary.not_before:%Y-%m-%d} to {summary.not_after:%Y-%m-%d}: its client is accepted at its next "
          "session")


def cmd_opcua_certs(args) -> None:
    from moldosc.serve.pki import PkiFolder

    summaries = PkiFolder.of_server(args.cert_dir).summaries()
    if args.json:
        print_json([dataclasses.asdict(s) | {"file": str(s.file), "not_before": s.not_before.isoformat(),
                                             "not_after": s.not_after.isoformat()} for s in summaries])
        return
    if not summaries:
        print(f"no certificates in {args.cert_dir}/pki (trusted, issuers, rejected)")
    for s in summaries:
        print(f"{s.folder:9s} {s.thumbprint[:16]}  {s.not_before:%Y-%m-%d}…{s.not_after:%Y-%m-%d}  {s.subject}  "
              f"{s.uri or '-'}")


def _refuse_ignored(args) -> None:
    """Options that would do nothing in this session are refused, not ignored."""
    for flag, given in (("--users", args.users is not None), ("--cert-dir", args.cert_dir is not None),
                        ("--allow-anonymous", args.allow_anonymous)):
        if given and args.opcua is None and args.web is None:
            raise ConfigError(f"{flag} applies to the OPC UA server and the web view: give --opcua ENDPOINT or "
                              "--web HOST:PORT with it, or leave it out")
    if args.allow_insecure and args.opcua is None:
        raise ConfigError("--allow-insecure applies to the OPC UA server: give --opcua ENDPOINT with it, or leave it "
                          "out")
    if args.cpu is not None and not args.realtime:
        raise ConfigError("--cpu applies with --realtime: give both, or leave --cpu out")
    for flag, given in (("--udp-key", args.udp_key is not None), ("--udp-allow", bool(args.udp_allow)),
                        ("--udp-insecure-no-auth", args.udp_insecure_no_auth)):
        if given and args.udp is None:
            raise ConfigError(f"{flag} applies to the UDP fast path: give --udp HOST:PORT with it, or leave it out")
    if any(o.partition("=")[0].strip().replace(" ", "") == "operation.control_rate" for o in args.overrides):
        raise ConfigError("--set operation.control_rate: serve steps the plant at --rate, which sets the control "
                          "rate; give --rate instead")
    interfaces = args.udp is not None or args.opcua is not None
    if args.allow_remote and not interfaces and args.web is None:
        raise ConfigError("--allow-remote applies to --udp / --opcua / --web: give one of them, or leave it out")
    if args.controller == "external":
        if not interfaces:
            raise ConfigError("--controller external (the default) takes the valve command from a controller over "
                              "--udp or --opcua: give one, or --controller p / imc to run the plant's own")
    elif args.watchdog is not None:
        raise ConfigError(f"--watchdog applies to --controller external: the {args.controller} controller is "
                          "inside the loop and never falls silent")


def _web_options(args, users, cert_dir: Path):
    from moldosc.serve.web.server import WebOptions

    return WebOptions(endpoint=args.web, users=users, cert_dir=cert_dir, allow_anonymous=args.allow_anonymous,
                      allow_remote=args.allow_remote)


def cmd_view(args) -> int:
    """Replay a recording in the web view until Ctrl-C (or --duration)."""
    import time as _time

    from moldosc.serve.endpoints import check_endpoints
    from moldosc.serve.users import load_users
    from moldosc.serve.web.server import WebServer, check_web_cert_dir, check_web_options
    from moldosc.serve.web.sources import Recording

    cert_dir = Path(args.cert_dir or ".moldosc-opcua")
    check_web_cert_dir(cert_dir, https=args.allow_remote)
    options = _web_options(args, load_users(args.users), cert_dir)
    check_endpoints(None, None, web=check_web_options(options))
    recording = Recording.read(args.recording)
    server = WebServer(recording, options)
    if args.allow_anonymous:
        print("WARNING: --allow-anonymous: the web view accepts anonymous viewers", file=sys.stderr)
    server.start()
    start, end = recording.span
    try:
        print(f"replaying {args.recording} ({recording.plant.name}, {start:g} … {end:g} s) on {server.url}; Ctrl-C "
              "stops", flush=True)
        if recording.first_sample:
            print(f"  the session was reset or restored while recording: replaying the run after the last time, "
                  f"from sample {recording.first_sample}", flush=True)
        if server.fingerprint:
            print(f"  web view certificate SHA-256 {server.fingerprint}", flush=True)
        stop_at = None if args.duration is None else _time.monotonic() + args.duration
        while stop_at is None or _time.monotonic() < stop_at:
            _time.sleep(0.2)
    except KeyboardInterrupt:
        stopping.clear()
    finally:
        server.stop()
    return 0


def cmd_serve(args) -> int:
    import time as _time

    from moldosc.serve.endpoints import check_endpoints, parse_web
    from moldosc.serve.server import check_recording, check_timing, status_line
    from moldosc.serve.testbed import open_testbed

    # Everything that can be refused is, before the plant is built or anything listens.
    _refuse_ignored(args)
    refuse_set_of_flag_keys(args, {"operation.controller": "--controller"})
    external = args.controller == "external"
    # The default fits a session shorter than itself (a given --watchdog longer than the session is refused).
    default = DEFAULT_WATCHDOG_S if args.duration is None else min(DEFAULT_WATCHDOG_S, args.duration)
    watchdog = args.watchdog if args.watchdog is not None else max(default, 2.0 / args.rate)
    check_timing(args.rate, watchdog, external, args.duration, record=args.record is not None)
    if args.record is not None:
        check_recording(args.record, args.rate, args.duration)
    web_endpoint = None if args.web is None else parse_web(args.web, allow_remote=args.allow_remote)
    check_endpoints(args.udp, args.opcua, args.allow_remote, web=web_endpoint)
    udp_key = None
    if args.udp_key is not None:
        from moldosc.serve.packets import load_key

        udp_key = load_key(args.udp_key)
    options = web = None
    if args.opcua is not None or args.web is not None:
        from moldosc.serve.opcua import OpcUaOptions, check_cert_dir
        from moldosc.serve.users import load_users

        cert_dir = Path(args.cert_dir or ".moldosc-opcua")
        check_cert_dir(cert_dir)
        users = load_users(args.users)
        if args.opcua is not None:
            options = OpcUaOptions(endpoint=args.opcua, users=users, cert_dir=cert_dir,
                                   allow_anonymous=args.allow_anonymous, allow_insecure=args.allow_insecure,
                                   allow_remote=args.allow_remote)
        if args.web is not None:
            web = _web_options(args, users, cert_dir)
    plant = plant_of(args)
    check_matched_overrides(plant, args.overrides)
    if args.duration is not None and plant.friction is not None:
        from moldosc.engine import build_spec

        build_spec(plant, duration_s=args.duration)  # the core's rule: a friction event the session never reaches
    if args.allow_anonymous:
        doors = " and ".join(d for d, on in (("the OPC UA server", options), ("the web view", web)) if on)
        print(f"WARNING: --allow-anonymous: {doors} accept{'s' if ' and ' not in doors else ''} anonymous viewers",
              file=sys.stderr)
    if args.allow_insecure:
        print("WARNING: --allow-insecure: the OPC UA server accepts unencrypted, unsigned connections",
              file=sys.stderr)
    testbed = open_testbed(plant, args.controller, args.rate, args.udp, watchdog, record=args.record is not None,
                           allow_remote=args.allow_remote, opcua=options, udp_key=udp_key,
                           udp_insecure=args.udp_insecure_no_auth,
                           udp_allow=tuple(args.udp_allow or ()),
                           realtime_priority=REALTIME_PRIORITY if args.realtime else None, cpu=args.cpu, web=web)
    if args.udp_insecure_no_auth:  # once it serves: a refused session says only why
        print("WARNING: --udp-insecure-no-auth: the UDP fast path takes unauthenticated packets: any local process "
              "can command the valve", file=sys.stderr)
    session = testbed.session
    if args.record is not None:
        try:
            session.start_recording(args.record)
        except BaseException:
            testbed.stop()
            raise
    # Ctrl-C, SIGTERM and SIGHUP (raised here as KeyboardInterrupt, see moldosc.cli.main) end the session
    # the same way as --duration: the loop stops and the recording is written.
    # With --json, standard output is the final status alone: the running lines go to standard error.
    lines = sys.stderr if args.json else sys.stdout
    try:
        udp = session.realtime.udp_address
        scheduling = session.status()["scheduling"] + (f" on CPU {args.cpu}" if args.cpu is not None else "")
        print(f"serving {plant.name} ({args.controller} controller) at {args.rate:g} Hz, {scheduling}"
              + (f"; UDP fast path on {udp}" if udp else "") + (f"; OPC UA on {args.opcua}" if options else "")
              + (f"; web view on {testbed.web.url}" if testbed.web else "") + "; Ctrl-C stops", flush=True, file=lines)
        if testbed.web is not None and testbed.web.fingerprint:
            print(f"  web view certificate SHA-256 {testbed.web.fingerprint}", flush=True, file=lines)
        stop_at = None if args.duration is None else _time.monotonic() + args.duration
        while stop_at is None or _time.monotonic() < stop_at:
            _time.sleep(min(1.0, max(0.0, stop_at - _time.monotonic())) if stop_at else 1.0)
            status = session.status()
            print("  " + status_line(status), flush=True, file=lines)
            if status["error"]:
                break
    except KeyboardInterrupt:
        # The stop is this command's way to end: handled here, so it does not abandon the recording. A
        # second signal from now on does.
        stopping.clear()
    status = testbed.stop()
    if args.record is not None:
        print("  completing the recording (a second Ctrl-C leaves it as the .part.h5 file beside it)", flush=True,
              file=lines)
        session.write_recording(args.record, status)
        print(f"  recording written to {args.record} ({status['steps']} steps)", file=lines)
    if args.json:
        print_json(status)
    if status["error"]:
        # The plant left its range (the loop diverged): bad input as in `simulate`, after the recording.
        print(f"moldosc serve: error: the loop stopped: {status['error']}", file=sys.stderr)
        return EXIT_USAGE
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("fmu", help="the plant as an FMI 2.0 co-simulation FMU")
    fmu_sub = p.add_subparsers(dest="fmu_command", required=True, metavar="ACTION")
    e = fmu_sub.add_parser("export", help="write PRESET as FILE.fmu")
    plant_arguments(e)
    e.add_argument("--controller", choices=list(CONTROLLER_KINDS), default=EXTERNAL_CONTROLLER,
                   help="none: input u drives the valve (default); p / imc: input r, internal controller; "
                        "mold-tracking is refused (it follows the phase of the spec's waveform, which r does not "
                        "carry)")
    e.add_argument("--n", type=cells, help=CELLS_HELP)
    # The free space an FMU needs is checked at its exact size once it is packed (moldosc.fmu.export_fmu).
    output_argument(e, "--out", "FILE.fmu", "the FMU to write", suffixes=(".fmu",), required=True)
    e.add_argument("--external-force", action="store_true",
                   help="add the input F_ext [N]: a force on the mold (up positive) beside the plant's friction")
    e.set_defaults(func=cmd_fmu_export)

    p = sub.add_parser("udpkey", help="make a key for the UDP fast path's authenticated packets (mode 0600)")
    p.add_argument("file", metavar="FILE", help="the key file to make (never replaced)")
    p.set_defaults(func=cmd_udpkey)

    p = sub.add_parser("opcua", help="administer the OPC UA server: its users and the client certificates it trusts")
    admin = p.add_subparsers(dest="opcua_command", required=True, metavar="ACTION")
    a = admin.add_parser("adduser", help="add an account to a users file, its password kept as an scrypt key "
                         "(asked at a terminal, else read from standard input)")
    a.add_argument("file", metavar="FILE", help="the users file (made if missing, readable by you only)")
    a.add_argument("name", metavar="NAME", help="the user name")
    a.add_argument("--role", choices=ROLES, default="operator",
                   help="viewer: read and subscribe; operator: also write the inputs and call methods (default)")
    a.add_argument("--replace", action="store_true", help="change the role or password of an existing account")
    a.set_defaults(func=cmd_opcua_adduser)
    t = admin.add_parser("trust", help="trust a client certificate: a file, or the start of the thumbprint of a "
                         "rejected one (`certs` lists them)")
    t.add_argument("certificate", metavar="CERT", help="a DER or PEM file, or a thumbprint's first characters")
    t.add_argument("--cert-dir", default=".moldosc-opcua", metavar="DIR", help="the server's --cert-dir")
    t.set_defaults(func=cmd_opcua_trust)
    c = admin.add_parser("certs", help="list the trusted, issuer and rejected certificates")
    c.add_argument("--cert-dir", default=".moldosc-opcua", metavar="DIR", help="the server's --cert-dir")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_opcua_certs)

    p = sub.add_parser("serve", help="the plant in real time, for a production controller (UDP fast path)")
    plant_arguments(p)
    p.add_argument("--controller", choices=["external", *LAW_KINDS], default="external",
                   help="external: the valve command comes from the connected controller (default)")
    p.add_argument("--rate", type=positive_float, default=1000.0, metavar="HZ",
                   help="step rate, at least 10, at most what one step's measured cost allows (default 1000)")
    p.add_argument("--udp", metavar="HOST:PORT", help="listen for command packets (loopback unless --allow-remote)")
    p.add_argument("--udp-key", metavar="FILE", help="authenticate the UDP packets (version 3, HMAC-SHA256 bound "
                   "to the run's nonce) with this key (`moldosc udpkey FILE`); needed unless --udp-insecure-no-auth")
    p.add_argument("--udp-insecure-no-auth", action="store_true",
                   help="INSECURE: without --udp-key, take unauthenticated version 1 packets on a loopback --udp "
                   "(any local process can command the valve; warns)")
    p.add_argument("--udp-allow", type=_addresses, metavar="ADDR,...",
                   help="read UDP packets only from these source addresses")
    p.add_argument("--opcua", metavar="ENDPOINT", help="serve OPC UA, e.g. opc.tcp://127.0.0.1:4840/moldosc/")
    p.add_argument("--users", metavar="FILE", help="OPC UA accounts, name:role:key per line (`moldosc opcua adduser`; "
                   "else $MOLDOSC_OPCUA_USERS)")
    output_argument(p, "--cert-dir", "DIR", "where the server's certificate is created on first start (default "
            ".moldosc-opcua)", folder=True)
    p.add_argument("--allow-anonymous", action="store_true", help="OPC UA: accept anonymous clients (warns)")
    p.add_argument("--allow-insecure", action="store_true", help="OPC UA: offer the None security policy (warns)")
    p.add_argument("--web", metavar="HOST:PORT", help="serve the live view in a browser, e.g. 127.0.0.1:8080 (loopback "
                   "unless --allow-remote, then HTTPS with the certificate in --cert-dir); the same users as OPC UA")
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback --udp / --opcua / --web addresses")
    p.add_argument("--realtime", action="store_true",
                   help=f"run the loop's thread under SCHED_FIFO (priority {REALTIME_PRIORITY}) with the memory "
                        "locked; needs CAP_SYS_NICE / an rtprio limit, said if missing")
    p.add_argument("--cpu", type=lambda text: whole_number(text, 0, None), metavar="N",
                   help="with --realtime: the CPU the loop's thread runs on")
    p.add_argument("--watchdog", type=positive_float, metavar="S",
                   help="external mode: silence after which the valve goes to its safe position, at least one "
                        f"step (default {DEFAULT_WATCHDOG_S:g}, or 2 steps if longer; measured by `moldosc bench "
                        "--soak`)")
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="stop after S seconds of wall time (Ctrl-C, SIGTERM or SIGHUP stop it before)")
    output_argument(p, "--record", "FILE.h5", "stream every step to HDF5 (as FILE.*.part.h5 while serving)",
                    suffixes=(".h5", ".hdf5"))
    p.add_argument("--json", action="store_true", help="print the final status as JSON")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("view", help="replay a recording (simulate --out, serve --record) in the web view")
    p.add_argument("recording", metavar="FILE.h5", help="the recording to replay")
    p.add_argument("--web", metavar="HOST:PORT", default="127.0.0.1:8080",
                   help="where to serve the view (default 127.0.0.1:8080; HTTPS beyond loopback)")
    p.add_argument("--users", metavar="FILE", help="the accounts (`moldosc opcua adduser`; else $MOLDOSC_OPCUA_USERS)")
    output_argument(p, "--cert-dir", "DIR", "the audit log and, beyond loopback, the HTTPS certificate (default "
                    ".moldosc-opcua)", folder=True)
    p.add_argument("--allow-anonymous", action="store_true", help="let visitors view without logging in (warns)")
    p.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --web address (HTTPS)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds of wall time")
    p.set_defaults(func=cmd_view)
