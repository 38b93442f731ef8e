"""The residual tests of eq. (26) and the CUSUM: window sums and Page's recursion, noise
copies, thresholds learned from nominal data that stay silent on nominal data and catch a
sensor bias, and the online monitor raising exactly the alarms the offline tests find in the
same run."""

import json
import subprocess

import numpy as np
import pytest
from support import rbs_cmd, vehicle_db

from cosim.measurement import noise_copy, samples_per_period
from cosim.node import Inputs, NodeContext
from diagnosis import residuals as R
from diagnosis.online.residual_node import ResidualMonitor
from scenarios.nominal import reference, residual_thresholds
from scenarios.run import run
from scenarios.scenario import load_scenario
from studies.scoring import residual_alarms, rising_alarms

DB = vehicle_db()
NAMES = [name for _, name, _ in DB.monitored_signals()]


def test_window_sums_are_the_sums_of_the_last_51_samples():
    rng = np.random.default_rng(0)
    z2 = rng.random((300, 3))
    s = R.window_sums(z2)
    for k in (0, 10, 50, 51, 52, 299):
        assert s[k] == pytest.approx(z2[max(0, k - 50) : k + 1].sum(axis=0))


def test_noise_copies_have_the_papers_snr():
    x = np.linspace(-50, 300, 200_000)[:, None]
    noisy = noise_copy(x, np.random.default_rng(1))
    snr = 10 * np.log10(np.sum(x**2) / np.sum((noisy - x) ** 2))
    assert snr == pytest.approx(22.2, abs=0.05)


@pytest.fixture(scope="module")
def short():
    return load_scenario("profile2").replace(duration=80.0)


def test_nominal_noise_copies_pass_and_a_bias_fails(short):
    ref = reference(short)
    th = residual_thresholds(short)
    rng = np.random.default_rng(12345)  # other seeds than those the thresholds came from
    for _ in range(5):
        r = noise_copy(ref, rng) - ref
        assert (R.first_exceedance(R.statistic(r, ref), th.sums) < 0).all()
        assert not R.cusum_over(r, ref, th.cusum).any()
    biased = ref.copy()
    j = NAMES.index("Vehicle_Speed")
    biased[400:, j] *= 1.1  # a 10 % sensor bias from 40 s
    r = noise_copy(biased, rng) - ref
    first = R.first_exceedance(R.statistic(r, ref), th.sums)
    assert 400 <= first[j] <= 600, first[j]  # within 20 s
    assert (np.delete(first, j) < 0).all()
    sequential = R.first_exceedance(R.cusum_over(r, ref, th.cusum), 0.5)
    assert 400 <= sequential[j] <= 450, sequential[j]  # within 5 s
    assert (np.delete(sequential, j) < 0).all()


def test_the_cusum_is_pages_recursion_and_its_drift_half_the_bias():
    rng = np.random.default_rng(3)
    ref = 10.0 + rng.random((500, 2))
    scales = np.stack([R.cusum_scale(ref, f) for f in R.CUSUM_FLOORS], axis=1)
    r = rng.standard_normal((500, 2)) * scales[:, 0]
    online = R.Cusum(2)
    steps = np.array([online.step(z) for z in r[:, None, :] / scales])  # samples, floors, signals
    assert R.cusum(r, ref) == pytest.approx(steps.transpose(1, 0, 2), abs=1e-9)
    assert R.drift(0.05) == pytest.approx(0.05 / 2 / 0.006**0.5)
    up, down = np.zeros(2), np.zeros(2)  # Page's two recursions, written out
    for k, z in enumerate(r / scales[:, 0]):
        up = np.maximum(0, up + z - R.drift())
        down = np.maximum(0, down - z - R.drift())
        assert np.maximum(up, down) == pytest.approx(steps[k, 0])


def test_the_coupling_test_is_the_glr_of_its_windows_online_as_offline():
    rng = np.random.default_rng(4)
    ref = 10.0 + rng.random((2000, 3))
    a = np.sin(np.arange(2000) / 30.0)
    r = rng.standard_normal((2000, 3)) * 0.05
    online = R.CouplingGLR(ref, a)
    assert R.coupling_glr(r, ref, a) == pytest.approx(np.array([online.step(x) for x in r]))
    w, k, best = R.coupling_weights(ref), 1500, np.zeros(3)
    for width in R.COUPLING_WINDOWS:  # written out: |sum w r a| / sqrt(sum w a^2) of each
        if width <= k + 1:
            s = slice(k - width + 1, k + 1)
            num = (w[s] * r[s] * a[s, None]).sum(axis=0)
            best = np.maximum(best, np.abs(num) / np.sqrt((w[s] * a[s, None] ** 2).sum(axis=0)))
    assert R.coupling_glr(r, ref, a)[k] == pytest.approx(best)
    assert (R.coupling_glr(r, ref, a)[: min(R.COUPLING_WINDOWS) - 1] == 0).all()
    coupled = r + 0.02 * a[:, None] * ref  # a residual that moves with the acceleration
    assert R.coupling_glr(coupled, ref, a)[-1].min() > 3 * R.coupling_glr(r, ref, a).max()


def test_the_online_monitor_raises_what_the_offline_test_finds(short):
    ref, th = reference(short), residual_thresholds(short)
    scenario = short.replace(faults=["F7:onset=30"], noise=False, duration=60.0)
    monitor = ResidualMonitor(DB, ref, th)
    result = run(scenario, observers=[monitor])
    r = result.signals - ref[: len(result.signals)]
    offline = residual_alarms(R.statistic(r, ref), th.sums, 0.1, NAMES)
    offline += rising_alarms(R.cusum_over(r, ref, th.cusum), 0.1, NAMES, "cusum")
    z = R.coupling_glr(r, ref, R.acceleration(ref, NAMES))
    offline += rising_alarms(z > th.coupling, 0.1, NAMES, "coupling")
    online = [(a.time, a.test, a.message) for a in monitor.alarms]
    assert sorted(online) == sorted(offline) and online
    assert {test for _, test, _ in online} == {"residual", "cusum", "coupling"}
    assert all(t >= 30 for t, _, _ in online)


def test_the_online_monitor_takes_no_signal_for_0_before_its_message_is_heard(short):
    """An ECU of the user's own may speak late: until its first frame its signals have no
    value, and the residual tests see no residual there; once heard, they test it."""
    ref, th = reference(short), residual_thresholds(short)
    monitor = ResidualMonitor(DB, ref, th)
    monitor.start(NodeContext(dt=short.dt, seed=0))
    late = DB.signal_message["Battery_SOC"]
    inputs, every = Inputs(short.dt), samples_per_period(short.dt)
    for k in range(0, 40 * every, every):  # 4 s: the others heard, the battery's message not
        inputs.tick, j = k, k // every
        for i, name in enumerate(NAMES):
            if DB.signal_message[name] != late:
                inputs.values[name] = float(ref[j, i])
                inputs.last_tick[DB.signal_message[name]] = k
        monitor.step(k * short.dt, inputs)
    assert monitor.alarms == []
    for k in range(40 * every, 60 * every, every):  # heard, and far off the reference
        inputs.tick, j = k, k // every
        for i, name in enumerate(NAMES):
            inputs.values[name] = float(ref[j, i]) * (2.0 if name == "Battery_SOC" else 1.0)
            inputs.last_tick[DB.signal_message[name]] = k
        monitor.step(k * short.dt, inputs)
    assert monitor.alarms and {a.message for a in monitor.alarms} == {"Battery_SOC"}
    assert min(a.time for a in monitor.alarms) >= 4.0


@pytest.mark.slow
@pytest.mark.parametrize(
    "profile, seconds", [("profile1", 5), ("profile1", 30), ("profile1", 60), ("profile2", 60)]
)
def test_rbs_run_monitor_with_the_noise_in_the_loop_raises_no_alarm_on_a_nominal_run(
    profile, seconds, tmp_path
):
    """`rbs run --monitor`'s residual tests learn from nominal runs with the noise in the loop
    (seeds of their own), where the car wanders from the reference: a run of another seed,
    here the scenario's default, stays silent (with 3 learning runs and the data set's margins,
    the three of Profile 1 alarmed)."""
    out = tmp_path / "run"
    done = subprocess.run(
        rbs_cmd("run", profile, "--duration", str(seconds), "--monitor", "--out", str(out)),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "residual_alarms.json").read_text()) == []
    assert json.loads((out / "alarms.json").read_text()) == []
