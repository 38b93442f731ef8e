"""A battery control unit of someone else's that speaks no lockstep: a plain python-can
program (python-can and cantools, nothing of the testbed's) on a real bus, ``vcan0`` or
python-can's ``udp_multicast``, running by the wall clock as an ECU does.

Every 10 ms of its own clock (times ``--speed``: 0.25 runs four times slower than real
time) it takes the Batt_Sensors frames that came, counts the battery current into its state
of charge (the paper's eq. 8, as the testbed's BCU does), and every 100 ms sends
BattParam_ECU with it and its alive counter. It runs until the bus has been quiet for
``--quiet`` seconds after the first Batt_Sensors frame.

    python pythoncan_bcu.py --interface socketcan --channel vcan0 --dbc dbc/rbs.dbc
"""

from __future__ import annotations

import argparse
import time

import can
import cantools


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--interface", default="socketcan")
    p.add_argument("--channel", default="vcan0")
    p.add_argument("--port", type=int, help="udp_multicast: the port")
    p.add_argument("--dbc", required=True)
    p.add_argument("--speed", type=float, default=1.0, help="its clock against real time")
    p.add_argument("--soc", type=float, default=0.6, help="initial state of charge")
    p.add_argument("--capacity", type=float, default=6.0, help="Ah at 25 degC")
    p.add_argument("--quiet", type=float, default=2.0, help="s of a quiet bus before it ends")
    args = p.parse_args()

    db = cantools.database.load_file(args.dbc)
    rx, tx = db.get_message_by_name("Batt_Sensors"), db.get_message_by_name("BattParam_ECU")
    dt, every = 0.01, round(tx.cycle_time / 10)
    extra = {"port": args.port} if args.port else {}
    soc, current, temperature, counter = args.soc, None, 25.0, 0
    heard = None
    with can.Bus(interface=args.interface, channel=args.channel, **extra) as bus:
        start = time.monotonic()
        k = 0
        while heard is None or time.monotonic() - heard < args.quiet:
            while (frame := bus.recv(0.0)) is not None:
                if frame.arbitration_id == rx.frame_id and not frame.is_extended_id:
                    values = rx.decode(frame.data, decode_choices=False)
                    current, temperature = values["Battery_Current"], values["Battery_Temperature"]
                    heard = time.monotonic()
            if current is not None:
                capacity = args.capacity * clamp(1.0 + 0.002 * (temperature - 25.0), 0.9, 1.05)
                soc = clamp(soc - current * dt / (3600.0 * capacity), 0.0, 1.0)
            if k % every == 0:
                data = tx.encode({"Battery_SOC": soc, "BattParam_ECU_Counter": counter})
                bus.send(can.Message(arbitration_id=tx.frame_id, data=data, is_extended_id=False))
                counter = (counter + 1) & 0xFF
            k += 1
            time.sleep(max(0.0, start + k * dt / args.speed - time.monotonic()))
    print(f"bcu: the bus went quiet after {k} steps, SOC {soc:.4f}")


if __name__ == "__main__":
    main()
