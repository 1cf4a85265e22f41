"""The doors to production controllers: fmu export and serve."""

from __future__ import annotations

import sys
from pathlib import Path

from moldosc.cli.common import LAW_KINDS, cells, output_argument, plant_arguments, plant_of, positive_float, print_json
from moldosc.config import load_plant
from moldosc.tables import CONTROLLER_KINDS, EXTERNAL_CONTROLLER


def cmd_fmu_export(args) -> None:
    from moldosc.fmu import export_fmu

    overrides = list(args.overrides) + ([f"discretization.n={args.n}"] if args.n is not None else [])
    plant = load_plant(args.preset, args.config, overrides)
    result = export_fmu(plant, args.controller, args.out)
    print(f"{result.path}: FMI 2.0 co-simulation FMU of {plant.name} (controller {result.controller}, "
          f"model identifier {result.model_identifier}, GUID {result.guid})")

def cmd_serve(args) -> None:
    import time as _time

    from moldosc.serve.server import status_line
    from moldosc.serve.testbed import open_testbed

    plant = plant_of(args)
    options = None
    if args.opcua:
        from moldosc.serve.opcua import OpcUaOptions, load_users

        cert_dir = Path(args.cert_dir or ".moldosc-opcua")
        options = OpcUaOptions(endpoint=args.opcua, users=load_users(args.users), cert_dir=cert_dir,
                               allow_anonymous=args.allow_anonymous, allow_insecure=args.allow_insecure,
                               allow_remote=args.allow_remote)
        for flag, on in (("--allow-anonymous", args.allow_anonymous), ("--allow-insecure", args.allow_insecure)):
            if on:
                print(f"WARNING: {flag}: the OPC UA server accepts "
                      + ("anonymous clients" if flag == "--allow-anonymous" else "unencrypted, unsigned connections"),
                      file=sys.stderr)
    testbed = open_testbed(plant, args.controller, args.rate, args.udp, args.watchdog, record=args.record is not None,
                           allow_remote=args.allow_remote, opcua=options)
    session, opcua = testbed.session, testbed.opcua
    udp = session.realtime.udp_address
    print(f"serving {plant.name} ({args.controller} controller) at {args.rate:g} Hz"
          + (f"; UDP fast path on {udp}" if udp else "") + (f"; OPC UA on {args.opcua}" if opcua else "")
          + "; Ctrl-C stops", flush=True)
    stop_at = None if args.duration is None else _time.monotonic() + args.duration
    try:
        while stop_at is None or _time.monotonic() < stop_at:
            _time.sleep(min(1.0, max(0.0, stop_at - _time.monotonic())) if stop_at else 1.0)
            status = session.status()
            print("  " + status_line(status), flush=True)
            if status["error"]:
                print(f"  stopped: {status['error']}", flush=True)
                break
    except KeyboardInterrupt:
        pass
    status = testbed.stop()
    if args.record is not None:
        session.write_recording(args.record, status)
        print(f"  recording written to {args.record}")
    if args.json:
        print_json(status)


def register(sub) -> None:
    """Add this module's commands to the ``moldosc`` parser."""
    p = sub.add_parser("fmu", help="the plant as an FMI 2.0 co-simulation FMU")
    fmu_sub = p.add_subparsers(dest="fmu_command", required=True, metavar="ACTION")
    e = fmu_sub.add_parser("export", help="write PRESET as FILE.fmu")
    plant_arguments(e)
    e.add_argument("--controller", choices=list(CONTROLLER_KINDS), default=EXTERNAL_CONTROLLER,
                   help="none: input u drives the valve (default); p / imc: input r, internal controller")
    e.add_argument("--n", type=cells, help="cells per half beam (spectral: degree)")
    output_argument(e, "--out", "FILE.fmu", "the FMU to write", suffixes=(".fmu",), required=True)
    e.set_defaults(func=cmd_fmu_export)

    p = sub.add_parser("serve", help="the plant in real time, for a production controller (UDP fast path)")
    plant_arguments(p)
    p.add_argument("--controller", choices=["external", *LAW_KINDS], default="external",
                   help="external: the valve command comes from the connected controller (default)")
    p.add_argument("--rate", type=positive_float, default=1000.0, metavar="HZ", help="step rate (default 1000)")
    p.add_argument("--udp", metavar="HOST:PORT", help="listen for command packets (loopback unless --allow-remote)")
    p.add_argument("--opcua", metavar="ENDPOINT", help="serve OPC UA, e.g. opc.tcp://127.0.0.1:4840/moldosc/")
    p.add_argument("--users", metavar="FILE", help="OPC UA users, user:password per line (else $MOLDOSC_OPCUA_USERS)")
    output_argument(p, "--cert-dir", "DIR", "where the server's certificate is created on first start (default "
            ".moldosc-opcua)", folder=True)
    p.add_argument("--allow-anonymous", action="store_true", help="OPC UA: accept anonymous clients (warns)")
    p.add_argument("--allow-insecure", action="store_true", help="OPC UA: offer the None security policy (warns)")
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback --udp / --opcua addresses")
    p.add_argument("--watchdog", type=positive_float, default=0.02, metavar="S",
                   help="external mode: silence after which the valve goes to its safe position (default 0.02)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds of wall time")
    output_argument(p, "--record", "FILE.h5", "write every step to HDF5 when stopped", suffixes=(".h5", ".hdf5"))
    p.add_argument("--json", action="store_true", help="print the final status as JSON")
    p.set_defaults(func=cmd_serve)
