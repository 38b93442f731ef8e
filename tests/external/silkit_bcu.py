"""A battery control unit of someone else's, on Vector SIL Kit: written with SIL Kit's own
Python binding (silkit-py) and cantools, with nothing of the testbed's.

It joins the run as the participant ``bcu``, in SIL Kit's coordinated lifecycle, steps at the
run's 10 ms in SIL Kit's virtual time, and computes what the testbed's BCU does (coulomb
counting of the battery current, the paper's eq. 8): at the step at time t it takes the
Batt_Sensors frames sent before t, and every 100 ms it sends BattParam_ECU with the state of
charge and its alive counter. With ``--silent`` it steps and sends nothing; with ``--die-at S``
it exits at S seconds of virtual time, with ``--hang-at S`` it stops stepping there.

    python silkit_bcu.py --registry silkit://localhost:8500 --dbc dbc/rbs.dbc
"""

from __future__ import annotations

import argparse
import asyncio
import os
import threading
import time

import cantools
import SilKit_py as silkit

CONFIG = '{"Logging": {"Sinks": [{"Type": "Stdout", "Level": "Warn"}]}}'


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


class BatteryECU:
    def __init__(self, db, soc: float, capacity: float, dt: float):
        self.rx = db.get_message_by_name("Batt_Sensors")
        self.tx = db.get_message_by_name("BattParam_ECU")
        self.period = round(self.tx.cycle_time / 1000 / dt)
        self.soc, self.capacity, self.dt = soc, capacity, dt
        self.current = self.temperature = None
        self.counter = 0

    def take(self, data: bytes) -> None:
        values = self.rx.decode(data, decode_choices=False)
        self.current, self.temperature = values["Battery_Current"], values["Battery_Temperature"]

    def step(self, k: int) -> bytes | None:
        if self.current is not None:
            capacity = self.capacity * clamp(1.0 + 0.002 * (self.temperature - 25.0), 0.9, 1.05)
            self.soc = clamp(self.soc - self.current * self.dt / (3600.0 * capacity), 0.0, 1.0)
        if k % self.period:
            return None
        data = self.tx.encode({"Battery_SOC": self.soc, "BattParam_ECU_Counter": self.counter})
        self.counter = (self.counter + 1) & 0xFF
        return data


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--registry", default="silkit://localhost:8500")
    p.add_argument("--name", default="bcu")
    p.add_argument("--network", default="CAN1")
    p.add_argument("--dbc", required=True)
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--soc", type=float, default=0.6, help="initial state of charge")
    p.add_argument("--capacity", type=float, default=6.0, help="Ah at 25 degC")
    p.add_argument("--silent", action="store_true", help="step, but send nothing")
    p.add_argument("--die-at", type=float, metavar="S", help="exit at S s of virtual time")
    p.add_argument("--hang-at", type=float, metavar="S", help="stop stepping at S s")
    args = p.parse_args()

    ecu = BatteryECU(cantools.database.load_file(args.dbc), args.soc, args.capacity, args.dt)
    step_ns = round(args.dt * 1e9)
    participant = silkit.create_participant(
        silkit.participant_configuration_from_String(CONFIG), args.name, args.registry
    )
    lifecycle = participant.create_lifecycle_service(
        silkit.LifecycleConfiguration(silkit.OperationMode.Coordinated)
    )
    can = participant.create_can_controller("CAN", args.network)
    inbox: list[tuple[int, bytes]] = []  # (the sender's time, data) of Batt_Sensors
    lock = threading.Lock()

    def on_frame(_controller, event) -> None:
        if event.frame.can_id == ecu.rx.frame_id:
            with lock:
                inbox.append((event.timestamp, bytes(event.frame.data)))

    can.add_frame_handler(on_frame)
    lifecycle.set_communication_ready_handler(can.start)

    def on_step(now_ns: int, _duration_ns: int) -> None:
        if args.die_at is not None and now_ns >= args.die_at * 1e9:
            os._exit(3)
        while args.hang_at is not None and now_ns >= args.hang_at * 1e9:
            time.sleep(1)
        with lock:  # what was sent before now; a frame of now waits for the next step
            due = sorted((f for f in inbox if f[0] < now_ns), key=lambda f: f[0])
            inbox[:] = [f for f in inbox if f[0] >= now_ns]
        for _, data in due:
            ecu.take(data)
        data = ecu.step(now_ns // step_ns)
        if data is not None and not args.silent:
            can.send_frame(ecu.tx.frame_id, data)

    lifecycle.create_time_sync_service().set_simulation_step_handler(on_step, step_ns)
    state = asyncio.run(lifecycle.start_lifecycle())
    print(f"bcu: the run ended, {state}")


if __name__ == "__main__":
    main()
