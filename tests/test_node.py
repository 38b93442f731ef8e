"""The node runtime on both in-process buses: periods, counters, ages, the hook chain, and
bad frames counted rather than fatal."""

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import vehicle_db

from cosim.bus import BusSpec
from cosim.errors import ConfigError
from cosim.frames import canonical, rx_filters
from cosim.lockstep import drain, run_in_process
from cosim.node import Hook, Inputs, Node, NodeContext
from cosim.recorder import Recorder
from cosim.runtime import NodeRuntime
from ecus.bcu import BatteryCU
from ecus.brake_cu import BrakeCU
from ecus.common import Calibration
from ecus.driver import Driver
from ecus.engine_ecu import EngineECU
from ecus.motor_cu import Motor1CU, Motor2CU
from ecus.ptc import PowertrainController

DB = vehicle_db()


class Talker(Node):
    name = "talker"
    rx = ("Wheel_Sensors",)
    tx = ("Motor1Param_ECU", "Motor1Param_ECU_Limits", "BattParam_ECU")

    def step(self, t, rx: Inputs):
        return {
            "Motor1Param_ECU": {"Motor1_Torque_Demand": 10.0 + t},
            "Motor1Param_ECU_Limits": {
                "Motor1_Max_Propelling_Torque": 100.0,
                "Motor1_Max_Braking_Torque": 50.0,
            },
            "BattParam_ECU": {"Battery_SOC": 0.5},
        }


class Listener(Node):
    name = "listener"
    rx = ("Motor1Param_ECU", "Motor1Param_ECU_Limits", "BattParam_ECU")


def run(nodes, ticks, interface, hooks=None):
    spec = BusSpec(interface, channel=f"test-{interface}")
    buses = [spec.open(rx_filters(DB, n.rx)) for n in nodes]
    rts = [
        NodeRuntime(n, DB, b, 0.01, hooks=(hooks or {}).get(n.name, ()))
        for n, b in zip(nodes, buses, strict=True)
    ]
    ctx = NodeContext(dt=0.01, seed=0)
    for rt in rts:
        rt.start(ctx)
    try:
        for k in range(ticks):
            for rt in rts:
                rt.inputs.tick = k
                rt.deliver(k, canonical(drain(rt.bus)))
            for rt in rts:
                rt.transmit(k)
    finally:
        for b in buses:
            b.shutdown()
    return rts


class BackToBack:
    """Run again on another backend by subclassing (python-can's back2back pattern)."""

    interface = "rbs_local"

    def test_periods_follow_the_dbc_cycle_times(self):
        _, listener = run([Talker(), Listener()], 100, self.interface)
        # 10 ms, 20 ms, 100 ms messages over 1 s, the last tick's frames still in flight
        assert listener.rx_count == 99 + 50 + 10

    def test_alive_counters_increment_per_message(self):
        talker, listener = run([Talker(), Listener()], 300, self.interface)
        assert listener.inputs.values["Motor1Param_ECU_Counter"] == 298 % 256
        assert listener.inputs.values["BattParam_ECU_Counter"] == 29 % 256

    def test_latest_value_and_age(self):
        _, listener = run([Talker(), Listener()], 51, self.interface)
        rx = listener.inputs
        assert rx.get("Motor1_Torque_Demand") == pytest.approx(10.49, abs=0.02)  # of tick 49
        assert rx.age("Motor1Param_ECU") == 0.0
        assert rx.age("BattParam_ECU") == pytest.approx(0.09)  # 100 ms cycle: sent at tick 40
        assert rx.age("Wheel_Sensors") == float("inf") and not rx.received("Wheel_Sensors")
        assert rx.get("Wheel_Torque", 7.0) == 7.0

    def test_hooks_drop_change_and_add_frames(self):
        class DropBattery(Hook):
            def on_tx(self, frame):
                return None if frame.arbitration_id == 2 else frame

        class Double(Hook):
            def on_start(self, runtime):
                self.runtime = runtime

            def on_rx(self, frame):
                if frame.arbitration_id != 1:
                    return frame
                values = DB.codec("Motor1Param_ECU").decode(frame.data)
                values["Motor1_Torque_Demand"] *= 2
                data = DB.codec("Motor1Param_ECU").encode(values)
                return can.Message(arbitration_id=1, data=data, is_extended_id=False)

        class Extra(Hook):
            def on_start(self, runtime):
                self.runtime = runtime

            def on_tick(self, tick, t):
                if tick == 3:
                    self.runtime.output(
                        can.Message(arbitration_id=0x123, data=b"\1\2", is_extended_id=False)
                    )

        hooks = {"talker": [DropBattery(), Extra()], "listener": [Double()]}
        talker, listener = run([Talker(), Listener()], 11, self.interface, hooks)
        assert not listener.inputs.received("BattParam_ECU")
        assert talker.counts["tx_dropped"] == 2
        assert listener.inputs.get("Motor1_Torque_Demand") == pytest.approx(2 * 10.09, abs=0.04)
        assert talker.sent == 11 + 6 + 1  # the extra frame went out too


class DropBattery(Hook):
    """Drops the battery's frames, naming its message: it is given no other."""

    def __init__(self):
        self.given = []

    def on_tx(self, frame):
        self.given.append(frame.arbitration_id)
        return None

    def tx_messages(self):
        return frozenset({"BattParam_ECU"})


def test_a_hook_naming_its_messages_is_given_their_frames_alone():
    """On the compiled sender (run_in_process) and on the Python path (`run`) alike, the
    hook sees the 100 ms battery frames only; they are dropped, and the others go out."""
    hook = DropBattery()
    spec = BusSpec("rbs_local", channel="test-taken")
    nodes = [Talker(), Listener()]
    buses = [spec.open(rx_filters(DB, n.rx)) for n in nodes]
    rts = [
        NodeRuntime(n, DB, b, 0.01, hooks=h)
        for n, b, h in zip(nodes, buses, [[hook], []], strict=True)
    ]
    try:
        for rt in rts:
            rt.start(NodeContext(dt=0.01, seed=0))
        run_in_process(rts, 21)
    finally:
        for b in buses:
            b.shutdown()
    talker, listener = rts
    assert hook.given == [2, 2, 2] and talker.counts["tx_dropped"] == 3
    assert listener.received == 21 + 11 and not listener.inputs.received("BattParam_ECU")
    python = DropBattery()
    talker, listener = run([Talker(), Listener()], 21, "rbs_local", {"talker": [python]})
    assert python.given == hook.given and listener.rx_count == 20 + 10


def test_a_hook_naming_a_message_its_node_does_not_send_is_refused():
    """It would never be given a frame: a fault that never fires, in a run that completes."""

    class Typo(DropBattery):
        def tx_messages(self):
            return frozenset({"BattParam_ECUU"})

    spec = BusSpec("rbs_local", channel="test-typo")
    bus = spec.open(rx_filters(DB, Talker.rx))
    try:
        rt = NodeRuntime(Talker(), DB, bus, 0.01, hooks=[Typo()])
        with pytest.raises(ConfigError, match="Typo on node 'talker' acts on BattParam_ECUU"):
            rt.start(NodeContext(dt=0.01, seed=0))
    finally:
        bus.shutdown()


class TestRbsLocal(BackToBack):
    interface = "rbs_local"


class TestVirtual(BackToBack):
    interface = "virtual"


def test_rbs_local_is_a_python_can_interface_and_zero_copy():
    a = can.Bus(interface="rbs_local", channel="zc")
    b = can.Bus(interface="rbs_local", channel="zc", can_filters=[{"can_id": 5, "can_mask": 0x7FF}])
    c = can.Bus(interface="rbs_local", channel="zc")
    try:
        m = can.Message(arbitration_id=5, data=b"x", is_extended_id=False)
        a.send(m)
        a.send(can.Message(arbitration_id=6, data=b"y", is_extended_id=False))
        assert b.recv(0) is m  # the same object: no copy
        assert b.recv(0) is None  # ID 6 was not routed to b
        assert [f.arbitration_id for f in drain(c)] == [5, 6]
        assert a.recv(0) is None  # no own messages
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    a.shutdown()  # twice is fine


FRAMES = st.builds(
    lambda i, ext, data, remote: can.Message(
        arbitration_id=i if ext else i & 0x7FF,
        data=data,
        is_extended_id=ext,
        is_remote_frame=remote,
        check=False,
    ),
    st.one_of(st.sampled_from([c.frame_id for c in DB.codecs]), st.integers(0, 0x1FFFFFFF)),
    st.booleans(),
    st.binary(max_size=8),
    st.booleans(),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(FRAMES, max_size=30))
def test_random_frames_never_crash_a_node_or_the_logger(frames):
    """Any IDs, DLCs and payloads into every ECU and the logger: bad ones are counted."""
    cal = Calibration()
    nodes = [
        Driver(_Flat(), cal),
        PowertrainController(cal),
        BatteryCU(cal),
        EngineECU(),
        Motor1CU(),
        Motor2CU(),
        BrakeCU(cal),
        Recorder(DB, 20),
    ]
    ctx = NodeContext(dt=0.01, seed=0, db=DB)
    for node in nodes:
        rt = NodeRuntime(node, DB, _Sink(), 0.01)
        rt.start(ctx)
        rt.deliver(1, list(frames))
        rt.transmit(1)
        rt.deliver(2, list(frames))
        rt.transmit(10)
        bad = sum(rt.counts[k] for k in ("unknown_id", "malformed", "remote_or_error"))
        assert rt.rx_count == 2 * len(frames)
        assert bad <= 2 * len(frames)


class _Flat:
    def speed(self, t):
        return 5.0


class _Sink:
    def send(self, frame, timeout=None):
        pass
