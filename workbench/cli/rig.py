"""``workbench rig``: talk to a real controller, or emulate one.

``rig check gcs:PORT`` prints the controller's identity, limits, servo state, a histogram
of the host round-trip latency, and the stage's response delay: how long a small open-loop
voltage step takes to show in the reading (``--no-step`` skips it; it moves the stage by 1 %
of the voltage range and back). ``rig emulate --plant p753 [--link PATH]`` serves GCS 2.0 on a
pseudo-terminal backed by a simulator, so every rig path runs without hardware; point
``--plant gcs:PATH`` at it.
"""

from __future__ import annotations

from pathlib import Path

from workbench.cli.common import count, print_json


def add(sub, parents) -> None:
    p = sub.add_parser("rig", help="check a real controller, or emulate one on a pty",
                       description=__doc__, parents=parents)
    verbs = p.add_subparsers(dest="rig_verb", metavar="VERB", required=True)
    c = verbs.add_parser("check", help="identity, limits, servo state, round-trip latency")
    c.add_argument("spec", metavar="gcs:PORT[?baud=…]")
    c.add_argument("--trips", type=count(1, 1_000_000), default=200, help="round trips to time")
    c.add_argument("--no-step", action="store_true",
                   help="do not measure the response delay (it steps the stage by 1 %% of the "
                        "voltage range, open loop, and back)")
    c.add_argument("--json", action="store_true")
    c.set_defaults(run=check)
    e = verbs.add_parser("emulate", help="serve GCS 2.0 on a pseudo-terminal")
    e.add_argument("--plant", default="p753", help="preset or py:MODULE:CLASS behind it")
    e.add_argument("--plant-arg", action="append", default=[], metavar="KEY=VALUE")
    e.add_argument("--link", type=Path, help="make PATH a symlink to the pty")
    e.add_argument("--baud", type=count(50, 10_000_000), default=115200,
                   help="serial timing to emulate")
    e.declare(writes=("link",))
    e.set_defaults(run=emulate)


def check(args) -> int:
    import numpy as np

    from workbench.rigs import GcsPlant

    plant = GcsPlant(args.spec)
    try:
        c, axis = plant.client, plant.axis
        servo = c.query(f"SVO? {axis}")[0]
        voltage = c.values("VOL?", axis)
        trips = np.array([c.round_trip_s(f"POS? {axis}") for _ in range(args.trips)]) * 1e6
        info = plant.info
        response = None if args.no_step or servo.strip().endswith("=1") else \
            plant.response_delay_s()
        result = {"identity": plant.identity, "axis": axis,
                  "voltage_range_v": [info.command_min_v, info.command_max_v],
                  "travel_um": list(plant.travel), "servo": servo, "voltage_v": voltage,
                  "default_rate_hz": info.rate_hz,
                  "round_trip_us": {q: float(np.percentile(trips, p)) for q, p in
                                    (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))},
                  "query_wire_us": len(f"POS? {axis}\n") * 10 / c.baud * 1e6,
                  "response": response, "latency_s": info.latency_s}
    finally:
        plant.close()
    if args.json:
        print_json(result)
        return 0
    print(f"{args.spec}\n  identity      {result['identity']}")
    print(f"  axis {axis}        voltage {info.command_min_v:g} … {info.command_max_v:g} V, "
          f"travel {plant.travel[0]:.4g} … {plant.travel[1]:.4g} um, servo {servo}")
    print(f"  host-paced    {info.rate_hz:g} Hz by default (SVA + POS? per step)")
    edges = np.percentile(trips, [0, 10, 25, 50, 75, 90, 99, 100])
    counts, bins = np.histogram(trips, bins=np.unique(np.round(edges, 1)))
    print(f"  round trip    POS? over {args.trips} trips, us:")
    for n, a, b in zip(counts, bins[:-1], bins[1:]):
        print(f"    {a:8.0f} – {b:8.0f}  {'#' * max(1, round(40 * n / max(counts.max(), 1)))} {n}")
    q = result["query_wire_us"]
    print(f"  sampling      host-paced: SVA at once, the tick, then POS?; the reading is taken "
          f"when the device parses POS?, {q:.0f} us after the tick")
    if response and response.get("delay_s") is not None:
        d = response["delay_s"]
        print(f"  response      a {response['step_v']:.3g} V step shows in the reading after "
              f"{d * 1e3:.3g} ms (median of {response['steps']}, spread "
              f"{response['spread_s'] * 1e3:.2g} ms): declare a latency the stage has with "
              f"gcs:…?latency=S, or let `train narmax` find the input delay")
    elif response is not None:
        print("  response      the reading did not follow a 1 % step within 30 ms")
    return 0


def emulate(args) -> int:
    from workbench.composition.plants import PlantSpec, build_plant
    from workbench.config import parse_assignments
    from workbench.rigs.emulator import Device, PtyServer

    plant = build_plant(PlantSpec(args.plant,
                                  parse_assignments(args.plant_arg, option="--plant-arg")))
    server = PtyServer(Device(plant, name=args.plant), baud=args.baud, link=args.link)
    where = f"{args.link} -> {server.tty}" if args.link else server.tty
    print(f"emulating a GCS 2.0 controller with {args.plant} at {args.baud} baud on {where}\n"
          f"  try: workbench rig check gcs:{args.link or server.tty}\n  Ctrl-C to stop",
          flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0
