"""The compiled helpers against the Python they replace: the codec, a frame's length in bits
and the FMU stepper, value by value; and whole runs, ideal and timed, with faults that drop,
delay and flood frames, byte for byte with ``RBS_PURE_PYTHON=1`` (no helper at all).

Where the helpers cannot be built here, the comparisons skip and say why; the pure-Python
code is then what every other test runs."""

import ctypes
import json
import math
import os
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import rbs_cmd, vehicle_db

from cosim import framebits
from cosim.compiled import KERNEL
from cosim.framebits import arbitration_key
from cosim.traces import digest
from plant.instance import Plant
from plant.stepper import CtypesStepper, _native, stepper
from studies.dataset import load_dataset

DB = vehicle_db()
needs_kernel = pytest.mark.skipif(KERNEL is None, reason="the kernel's helper is not built here")

#: any float a node might hand the codec: out of range, infinite, NaN, negative zero
ANY_FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e6, 1e6),
    st.sampled_from([0.0, -0.0, 0.5, -0.5, 1.5, 2.5, -2.5]),
)


@needs_kernel
def test_every_codec_of_the_vehicle_dbc_is_compiled():
    assert all(c.native is not None and c.encode == c.native.encode for c in DB.codecs)


@needs_kernel
@settings(max_examples=400, deadline=None)
@given(st.sampled_from(DB.codecs), st.data())
def test_compiled_encoding_is_the_python_encoding(codec, data):
    values = {s.name: data.draw(ANY_FLOAT) for s in codec.signals}
    if data.draw(st.booleans()):  # a signal left out encodes as its default
        values.pop(codec.signals[0].name)
    assert codec.native.encode(values) == codec.py_encode(values)


@needs_kernel
@settings(max_examples=300, deadline=None)
@given(st.sampled_from(DB.codecs), st.binary(min_size=8, max_size=12))
def test_compiled_decoding_is_the_python_decoding(codec, payload):
    ours, theirs = codec.native.decode(payload), codec.py_decode(payload)
    assert list(ours) == list(theirs)
    assert all(_same(ours[k], theirs[k]) for k in theirs)
    into_c, into_py = {"kept": 1.0}, {"kept": 1.0}
    codec.native.decode_into(payload, into_c)
    codec.py_decode_into(payload, into_py)
    assert into_c.keys() == into_py.keys() and all(_same(into_c[k], into_py[k]) for k in into_py)


@needs_kernel
def test_a_short_frame_is_refused_by_both():
    codec = DB.codecs[0]
    for decode in (codec.native.decode, codec.py_decode):
        with pytest.raises(ValueError, match=codec.name):
            decode(b"\x00")


def _same(a, b) -> bool:
    """Equal to the bit, and of the same type (an integer signal decodes as an int)."""
    if type(a) is not type(b):
        return False
    return (
        a == b
        if isinstance(a, int)
        else math.copysign(1, a) == math.copysign(1, b)
        and (a == b or (math.isnan(a) and math.isnan(b)))
    )


@needs_kernel
@settings(max_examples=500, deadline=None)
@given(
    st.integers(0, 0x1FFFFFFF),
    st.booleans(),
    st.booleans(),
    st.binary(max_size=8),
)
def test_compiled_frame_length_is_the_python_one(frame_id, extended, remote, data):
    if not extended:
        frame_id &= 0x7FF
    key = arbitration_key(frame_id, extended, remote)
    dlc = len(data)
    payload = b"" if remote else data
    assert framebits.keyed_bits(key, payload, dlc) == framebits.py_keyed_bits(key, payload, dlc)


# -- the FMU stepper ------------------------------------------------------------------------


def _drive(plant: Plant, steps: int) -> np.ndarray:
    """The plant's real outputs after each of ``steps`` steps of a fixed input sweep."""
    rng = np.random.default_rng(7)
    names = [n for n in plant.input_names if plant.variables[n].type == "Real"]
    rows = []
    for k in range(steps):
        if k % 50 == 0:
            plant.set(
                **{n: float(v) for n, v in zip(names, rng.uniform(0, 1, len(names)), strict=True)}
            )
        plant.step()
        rows.append(plant.outputs().copy())
    return np.array(rows)


def test_the_compiled_stepper_steps_the_fmu_as_ctypes_does(fmu):
    if _native() is None:
        pytest.skip("the plant's stepper is not built here")
    with Plant(fmu) as compiled, Plant(fmu) as plain:
        plain._stepper = stepper(
            plain._fmu.component, plain._do_step, plain._writes, plain._reads, compiled=False
        )
        assert isinstance(plain._stepper, CtypesStepper)
        assert not isinstance(compiled._stepper, CtypesStepper)
        a, b = _drive(compiled, 600), _drive(plain, 600)
    assert a.tobytes() == b.tobytes() and np.ptp(a, axis=0).any()


#: fmi2SetReal/GetReal's shape and fmi2DoStep's, for calls whose status the test chooses
TRANSFER = ctypes.CFUNCTYPE(
    ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p
)
DO_STEP = ctypes.CFUNCTYPE(
    ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int
)


def _step_with(failing: int | None, compiled: bool) -> tuple[int, list[int]]:
    """One step through two writes, fmi2DoStep and two reads made of ctypes callbacks, the
    call ``failing`` answering fmi2Error, the others fmi2OK or fmi2Warning: what the step
    answered, and which calls were made."""
    made: list[int] = []

    def transfer(index):
        def call(component, refs, n, values):
            made.append(index)
            return 3 if index == failing else index % 2

        return TRANSFER(call)

    def do_step(component, t, h, flag):
        made.append(2)
        return 3 if failing == 2 else 1

    fns = [transfer(0), transfer(1), DO_STEP(do_step), transfer(3), transfer(4)]
    refs = [(ctypes.c_uint * 1)(0) for _ in range(4)]
    values = [(ctypes.c_double * 1)(0.0) for _ in range(4)]
    writes = [(fns[i], refs[i], 1, values[i]) for i in (0, 1)]
    reads = [(fns[3 + i], refs[2 + i], 1, values[2 + i]) for i in (0, 1)]
    step = stepper(ctypes.c_void_p(1), fns[2], writes, reads, compiled=compiled)
    assert isinstance(step, CtypesStepper) is not compiled
    return step.step(0.0, 0.01), made


@pytest.mark.parametrize("failing", [None, 0, 1, 2, 3, 4])
def test_both_steppers_name_the_first_failing_call(failing):
    """A warning is not a failure; nothing after the failing call is called."""
    if _native() is None:
        pytest.skip("the plant's stepper is not built here")
    for compiled in (True, False):
        answer, made = _step_with(failing, compiled)
        assert answer == (-1 if failing is None else failing)
        assert made == list(range(5 if failing is None else failing + 1))


# -- whole runs, compiled against pure Python ---------------------------------------------

RUNS = {
    "ideal-F2": ["profile1", "--bitrate", "none", "--fault", "F2:onset=2", "--trace", "blf,log"],
    "timed-F12": ["profile2", "--fault", "F12:onset=2,rate=4000", "--trace", "asc"],
    "timed-F11": ["profile2", "--fault", "F11:onset=2"],
    "udp-F2": ["profile1", "--bus", "udp_multicast", "--fault", "F2:onset=2", "--trace", "blf"],
}


def _run(args: list[str], out, pure: bool) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("RBS_PURE_PYTHON", None)
    if pure:
        env["RBS_PURE_PYTHON"] = "1"
    done = subprocess.run(
        rbs_cmd("run", *args, "--duration", "6", "--out", str(out)),
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return {
        p.name: digest(p)
        for p in sorted(out.iterdir())
        if p.name != "manifest.json"  # wall times and versions
    }


@needs_kernel
@pytest.mark.slow
@pytest.mark.parametrize("name", RUNS)
def test_a_run_gives_the_same_bytes_compiled_and_in_pure_python(name, tmp_path, fmu):
    compiled = _run(RUNS[name], tmp_path / "compiled", pure=False)
    pure = _run(RUNS[name], tmp_path / "pure", pure=True)
    assert len(compiled) >= 3 and compiled == pure


def _matrix(out, pure: bool) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("RBS_PURE_PYTHON", None)
    if pure:
        env["RBS_PURE_PYTHON"] = "1"
    args = ["--profiles", "profile1", "--faults", "F9", "F16", "--onset", "10"]
    args += ["--duration", "30", "--noise-copies", "1", "--out", str(out)]
    done = subprocess.run(
        rbs_cmd("matrix", *args), env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    ds = load_dataset(out)
    alarms = {p.name: json.loads(p.read_text())["alarms"] for p in (out / "cases").iterdir()}
    return alarms | {"rates": ds.rates.tobytes(), "counters": ds.counters.tobytes()}


@needs_kernel
@pytest.mark.slow
def test_the_monitors_watch_counts_and_checks_as_in_pure_python(tmp_path, fmu):
    """A matrix case's monitor (its watch called by the port in C): the same counter alarms,
    frame counts and alarm arrays as the Python watch, on message loss and stale data."""
    compiled = _matrix(tmp_path / "compiled", pure=False)
    pure = _matrix(tmp_path / "pure", pure=True)
    assert len(compiled) == 5 and compiled == pure
    assert {a["test"] for a in compiled["profile1-F9-onset10.json"]} >= {"counter"}
