"""A fault script of your own: the BCU's state of charge freezes at its value at the onset
(an estimator stuck after a reset, say), while the battery goes on charging and discharging.
Run it with ``rbs run profile1 --fault docs/howto/examples/stuck_soc.py:onset=20``."""

from faults.script import FaultScript, Param


class StuckSOC(FaultScript):
    name = "stuck_soc"
    description = "BCU's state of charge stuck at its value at the onset"
    node = "bcu"  # the node it attaches to: it sees every frame in and out of the BCU
    target = "Battery_SOC"
    params = {"offset": Param(0.0, "added to the stuck value", -1.0, 1.0)}

    def on_start(self) -> None:
        self.held = None

    def on_tx(self, name, frame):
        """Each frame the BCU sends: BattParam_ECU's SOC held from the onset on."""
        if name != "BattParam_ECU" or not self.active():
            return frame
        if self.held is None:
            self.held = self.db.codec(name).decode(frame.data)["Battery_SOC"]
            self.write(f"SOC held at {self.held:.4f}")
        return self.change(frame, Battery_SOC=self.held + self.values["offset"])
