"""Identification (flexjoint.studies.identification) on logs flexjoint did not write.

The logs come from tests/identification_oracle.py: scipy's DOP853 on the NumPy reference plant
with Pinocchio's rigid-body terms, drive values different on every joint, a Fourier excitation
designed by ``flexjoint excite``, encoders quantised to 2^19 (link) and 2^14 (motor) counts per
turn, Gaussian motor-torque noise. Each log is simulated once per test session (shared by the
xdist workers).

Tolerances, measured on these logs (and stated in docs/identification.md):
- paper arm, link and motor encoders (linear): K within 2 %, J within 5 % (the issue's), B within 5 %;
- Panda, motor side only (output error): J and B within 0.5 %, K within 3 % on joints 2-4 and
  15 % on joint 1; the wrist's K (joints 5-7, little load on their springs) flagged.
Every estimate lies within its reported 95 % interval, but for the binomial count of misses
that honest 95 % intervals make (assert_covered).
"""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

import identification_oracle as oracle
from flexjoint import load_scenario
from flexjoint.scenario.build import build
from flexjoint.cli.main import main
from flexjoint.util.errors import InputError
from flexjoint.studies.identification import identify
from flexjoint.model.arm import Drive, FlexibleArm
from flexjoint.model.reference import Fourier

# ``flexjoint excite paper-sim1 --period 6 --harmonics 4 --starts 2 --dq-max 1.5 --q-range 1``
# (max_iterations=60): condition number 535 (best random start 1977)
PAPER_EXCITATION = Fourier(
    offset=[0.1547108641813223, -0.46004955726580504, -0.24649209303942896],
    sin=[[0.0607515622685344, 0.1524650082552825, 0.19574168380585327, -0.23822665754916483],
         [-0.05459855015400872, 0.010978317085687968, -0.06849965559648856, 0.05953522069302461],
         [0.06598163767906906, -0.007187819170545135, -0.2529713644323376, 0.17682702348975848]],
    cos=[[-0.08018069098116798, -0.06177085773507567, -0.07591616705181845, 0.0631568515867398],
         [0.2229449120679261, 0.21840091398541125, 0.19940118105843613, -0.18069744984596853],
         [0.2585234975682015, 0.04832737501517335, -0.0734153535820342, 0.013056574038088313]],
    period=6.0)
PAPER_TRUTH = {"J": np.array([1.8e-4, 2.2e-4, 2.6e-4]), "B": np.array([0.8e-3, 1.2e-3, 1.0e-3]),
               "K": np.array([1.2e4, 1.5e4, 1.9e4])}
PAPER_FRICTION = {"Fc": np.array([0.02, 0.04, 0.03]), "friction_velocity": np.array([2.0, 2.0, 2.0])}
PAPER_NOISE = 0.01  # N m: 0.15 % to 0.9 % of the joints' peak motor torques

# ``flexjoint excite panda-elastic --period 5 --harmonics 3 --starts 1 --q-range 0.6``
# (max_iterations=40): condition number 202 (best random start 1215), within the file's limits
PANDA_EXCITATION = Fourier(
    offset=[0.037418323533107804, -0.6978024448354867, 0.06909721601746698, -2.606474823070135,
            -0.10987078076353843, 1.5341995778183066, 0.7332471746637633],
    sin=[[0.10599535575838193, 0.3831892661988645, -0.29079129605203696],
         [-0.28547944313690543, -0.2447038504548295, 0.25829571468218815],
         [0.04794651734895583, 0.35579391324444704, -0.25317811461261663],
         [0.19548539986878527, 0.03121759468418159, -0.08597352974571615],
         [0.020648505405709172, -0.226563320783289, 0.1441593787202896],
         [-0.09665918653222305, -0.3809633237974497, 0.28619527804237416],
         [-0.07352645474173936, -0.3476247858407594, 0.2562586754744194]],
    cos=[[0.014553370934340615, -0.09063837585453903, 0.03866668138709061],
         [-0.1460608818567345, 0.07602541167465118, -0.017560084982430026],
         [0.032170076477006315, -0.17584711119465066, 0.07457981870017737],
         [0.29451577662922246, -0.020719761080512808, -0.023515192478574583],
         [-0.08851620304562768, 0.33939333024737345, -0.14100634643820734],
         [-0.015562562364600407, 0.09077365971040874, -0.03861467516411495],
         [-0.04169685490715791, 0.16058645345667874, -0.06673877321328411]],
    period=5.0)
PANDA_NOISE = 0.002  # of each joint's peak motor torque


def _panda_truth(arm: FlexibleArm) -> dict:
    return {"J": arm.drive.J * np.array([1.1, 0.9, 1.05, 0.95, 1.15, 0.85, 1.0]),
            "B": np.array([1.2, 0.8, 1.0, 1.1, 0.9, 1.3, 0.7]) * 1e-4,
            "K": np.array([8000.0, 7500.0, 6500.0, 7000.0, 5000.0, 5500.0, 6000.0])}


@pytest.fixture(scope="session")
def logs_folder(tmp_path_factory):
    """A folder every xdist worker of this session shares (its base temp's parent)."""
    return tmp_path_factory.getbasetemp().parent / "identification-logs"


@pytest.fixture(scope="session")
def paper(logs_folder):
    rigid = load_scenario("paper-sim1")._built[0].rigid
    arm = FlexibleArm(rigid, Drive(r=0.04, n=3, **PAPER_TRUTH))

    def make():
        return oracle.simulate_log(arm, PAPER_EXCITATION, 16.0, oracle.Terms(oracle.pinocchio_model(rigid)),
                                   kp=0.5, kd=0.005, noise=PAPER_NOISE, seed=1)

    return oracle.cached(logs_folder, "paper", make)


@pytest.fixture(scope="session")
def paper_friction(logs_folder):
    rigid = load_scenario("paper-sim1")._built[0].rigid
    arm = FlexibleArm(rigid, Drive(r=0.04, n=3, **PAPER_TRUTH, **PAPER_FRICTION))

    def make():
        return oracle.simulate_log(arm, PAPER_EXCITATION, 10.0, oracle.Terms(oracle.pinocchio_model(rigid)),
                                   kp=0.5, kd=0.005, noise=PAPER_NOISE, seed=2)

    return oracle.cached(logs_folder, "paper-friction", make)


@pytest.fixture(scope="session")
def panda(logs_folder):
    from flexjoint.model.urdf import resolve

    scenario = load_scenario("panda-elastic")
    nominal = scenario._built[0]
    arm = FlexibleArm(nominal.rigid, Drive(r=nominal.drive.r, n=7, **_panda_truth(nominal)))
    model = oracle.pinocchio_model(nominal.rigid, str(resolve(scenario.arm.urdf)))

    def make():
        return oracle.simulate_log(arm, PANDA_EXCITATION, 10.0, oracle.Terms(model), kp=0.1, kd=0.002,
                                   noise=PANDA_NOISE, relative=True, seed=3)

    return oracle.cached(logs_folder, "panda", make)


def _outside(result, truth: dict, keys=("J", "B", "K"), joints=None, widen: float = 1.0) -> list[str]:
    """Estimates whose reported 95 % interval (widened ``widen`` times about the estimate)
    misses the truth."""
    out = []
    for key in keys:
        for i, value in enumerate(truth[key]):
            if joints is not None and i not in joints:
                continue
            e = result[f"{key}_{i + 1}"]
            low, high = e.value - widen * (e.value - e.low), e.value + widen * (e.high - e.value)
            if not low <= value <= high:
                out.append(f"{e.name} = {e.value:.6g}, interval [{e.low:.6g}, {e.high:.6g}], truth {value:.6g}")
    return out


def _allowed(count: int) -> int:
    """Misses of ``count`` honest 95 % intervals that happen with probability >= 1 % (binomial)."""
    from scipy.stats import binom

    return int(binom.ppf(0.99, count, 0.05))


def assert_covered(result, truth: dict, keys=("J", "B", "K"), joints=None) -> None:
    """The truth within the reported 95 % intervals: 95 % intervals miss 1 in 20, so of P of them
    at most the binomial 99 % quantile may, and none by more than 3.29 / 1.96 of its half-width
    (a 99.9 % interval)."""
    count = sum(1 for key in keys for i in range(truth[key].size) if joints is None or i in joints)
    misses = _outside(result, truth, keys, joints)
    assert len(misses) <= _allowed(count), misses
    assert _outside(result, truth, keys, joints, widen=3.29 / 1.96) == []


def _errors(result, truth: dict, key: str) -> np.ndarray:
    return np.array([result[f"{key}_{i + 1}"].value for i in range(truth[key].size)]) / truth[key] - 1.0


# --- the new laws in the compiled engine, against the NumPy reference ------------------------------

FOURIER_FRICTION = {"reference.kind": "fourier", "reference.period": 3.0, "reference.offset": [0.0, 0.2, -0.1],
                    "reference.sin": [[0.2, 0.05], [0.1, -0.1], [0.3, 0.02]],
                    "reference.cos": [[0.0, 0.1], [0.05, 0.0], [-0.1, 0.05]],
                    "drive.Fc": [0.02, 0.05, 0.03], "drive.friction_velocity": 2.0, "controller.kind": "fl"}


def test_fourier_and_friction_compiled_match_numpy_and_a_run_closes_the_loop(tmp_path):
    """The Fourier reference's traced law and the plant's friction term, in the compiled loop,
    give the NumPy loop's states (reference.Fourier.derivatives, plant.flexible_dynamics). Then
    (one compiled structure for both) a ``flexjoint run`` of it is valid DATA: identify its
    folder and get its drive back."""
    from flexjoint import simulate

    short = {**FOURIER_FRICTION, "simulation.t_final": 0.25}
    fast = simulate(load_scenario("paper-sim1", {**short, "simulation.engine": "fast"}))
    ref = simulate(load_scenario("paper-sim1", {**short, "simulation.engine": "reference"}))
    assert fast.meta["loop"] == "compiled" and ref.meta["loop"] == "python"
    assert np.abs(fast.x - ref.x).max() < 1e-9 * np.abs(ref.x).max()
    np.testing.assert_allclose(fast.q_ref, ref.q_ref, rtol=1e-12, atol=1e-13)

    runner = CliRunner()
    run = tmp_path / "run"
    sets = [f"--set={k}={v}" for k, v in {**FOURIER_FRICTION, "simulation.t_final": 6.0}.items()]
    res = runner.invoke(main, ["run", "paper-sim1", "--out", str(run), "--no-figures", *sets], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    res = runner.invoke(main, ["identify", str(run), "--out", str(tmp_path / "id"), "--friction", "coulomb",
                               "--validate", "0"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "linear: condition number" in res.output and "joint 3: K = " in res.output
    identified = load_scenario(tmp_path / "id" / "identified.toml")
    # exact data (RK4, no noise), 6 s of a two-harmonic excitation: K to 1e-4; joint 2 barely
    # moves its rotor (its B and Fc are flagged in the output), and every estimate lies within
    # its 95 % interval
    np.testing.assert_allclose(identified.drive.K, 1.5e4, rtol=1e-4)
    np.testing.assert_allclose(identified.drive.J, 2e-4, rtol=0.05)
    assert "warning: B_2: relative standard error" in res.output
    result = identify(run, friction="coulomb", validate=0.0)
    assert_covered(result, {"J": np.full(3, 2e-4), "B": np.full(3, 1e-3), "K": np.full(3, 1.5e4),
                            "Fc": np.array([0.02, 0.05, 0.03])}, ("J", "B", "K", "Fc"))
    np.testing.assert_allclose(identified.drive.J, [result[f"J_{i}"].value for i in (1, 2, 3)], rtol=1e-12)
    assert identified.drive.friction_velocity == [2.0, 2.0, 2.0]
    assert "identified by flexjoint identify (linear)" in identified.provenance["identified"]
    text = (tmp_path / "id" / "IDENTIFICATION.md").read_text()
    assert "| K_2 |" in text and "Condition number" in text


@pytest.mark.parametrize("hold", ["linear", "zoh"])
def test_playback_matches_numpy_rk4(paper, hold):
    """flexjoint.engine.run.run_playback (the compiled plant under a logged torque, linear between
    samples or held) against RK4 of plant.flexible_dynamics written here."""
    from flexjoint.studies.identification.playback import Playback
    from flexjoint.model.plant import flexible_dynamics

    rigid = load_scenario("paper-sim1")._built[0].rigid
    arm = FlexibleArm(rigid, Drive(r=0.04, n=3, **PAPER_TRUTH))
    tau, x0, dt, sub, samples = paper["tau_m"], paper["x"][1000], 1e-3, 2, 150
    out, done = Playback(arm, dt, hold).run([PAPER_TRUTH], x0[None], np.array([1000]), samples, tau, sub, 1e4)
    assert done[0] == samples
    h = dt / sub
    slope = 1.0 if hold == "linear" else 0.0
    x, expected = x0.copy(), [x0.copy()]
    for k in range(samples - 1):
        for j in range(sub):
            def u(c):
                return tau[1000 + k] + slope * (j + c) / sub * (tau[1001 + k] - tau[1000 + k])

            k1 = flexible_dynamics(arm, x, u(0.0))
            k2 = flexible_dynamics(arm, x + 0.5 * h * k1, u(0.5))
            k3 = flexible_dynamics(arm, x + 0.5 * h * k2, u(0.5))
            k4 = flexible_dynamics(arm, x + h * k3, u(1.0))
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        expected.append(x.copy())
    expected = np.array(expected)
    assert np.abs(out[0] - expected).max() < 1e-9 * np.abs(expected).max()


# --- the paper arm, link and motor encoders ------------------------------------------------------

def test_paper_arm_drive_within_intervals_and_tolerances(paper, tmp_path):
    log = oracle.write_csv(paper, tmp_path / "log.csv")
    result = identify(log, "paper-sim1")
    assert result.method == "linear"
    assert _outside(result, PAPER_TRUTH) == []  # all 9 inside their 95 % intervals on this log
    assert np.abs(_errors(result, PAPER_TRUTH, "K")).max() < 0.02
    assert np.abs(_errors(result, PAPER_TRUTH, "J")).max() < 0.05
    assert np.abs(_errors(result, PAPER_TRUTH, "B")).max() < 0.05
    assert 1.0 <= result.condition_number < 1e4
    assert result.warnings == []  # every parameter excited (relative SE <= 10 %)
    # the held-out 30 %: the identified model played back on the logged torque
    v = result.validation
    assert v is not None and v.t[0] >= 0.69 * paper["t"][-1]
    assert np.all(v.rms["tau"] < 1.5 * PAPER_NOISE)  # the torque residual is the sensor's noise
    assert np.all(v.rms["q"] < 0.01)
    # the outputs: a runnable scenario with the identified drive, the report and its figure
    from flexjoint import simulate
    from flexjoint.studies.identification.report import write_identification

    paths = write_identification(result, tmp_path / "id")
    assert paths["figure"].stat().st_size > 10_000
    text = paths["report"].read_text()
    assert "## Estimates" in text and "![validation](figures/validation.png)" in text and "| K_3 |" in text
    identified = load_scenario(paths["scenario"], {"simulation.t_final": 0.05})
    np.testing.assert_array_equal(identified.drive.K, [result[f"K_{i}"].value for i in (1, 2, 3)])
    assert simulate(identified).status == "ok"
    # the same log as Parquet gives the same estimates
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    pq.write_table(pa_csv.read_csv(log), tmp_path / "log.parquet")
    again = identify(tmp_path / "log.parquet", "paper-sim1", validate=0.3)
    np.testing.assert_allclose(again.drive["K"], result.drive["K"], rtol=1e-12)


def test_a_scenario_for_identification_needs_only_the_arm_and_r(paper, tmp_path):
    """A scenario file with [arm] and drive.r only (no J, B, K, no controller) is enough; the
    identified scenario gets the drive and a controller that runs (pd)."""
    (tmp_path / "arm.toml").write_text('name = "my-arm"\n[arm]\npreset = "paper"\n[drive]\nr = 0.04\n')
    result = identify(oracle.write_csv(paper, tmp_path / "log.csv"), tmp_path / "arm.toml", validate=0.0)
    assert np.abs(_errors(result, PAPER_TRUTH, "K")).max() < 0.02
    assert result.nominal == {} and "| K_1 | " in result.table() and "|  | N m/rad |" in result.table()
    assert result.scenario.name == "my-arm-identified" and result.scenario.controller.kind == "pd"
    np.testing.assert_allclose(result.scenario.drive.J, result.drive["J"])


def test_paper_arm_coulomb_friction(paper_friction, tmp_path):
    """--friction coulomb: Fc with the log's smooth sign (eps given, as a user gives their
    drive's), and K, J, B as without friction."""
    log = oracle.write_csv(paper_friction, tmp_path / "log.csv")
    result = identify(log, "paper-sim1", friction="coulomb", friction_velocity=2.0, validate=0.0)
    truth = {**PAPER_TRUTH, **PAPER_FRICTION}
    assert_covered(result, truth, ("J", "B", "K", "Fc"))
    assert np.abs(_errors(result, truth, "K")).max() < 0.02
    assert np.abs(_errors(result, truth, "J")).max() < 0.05
    assert np.abs(_errors(result, truth, "Fc")).max() < 0.1
    np.testing.assert_array_equal(result.drive["friction_velocity"], 2.0)
    assert result.validation is None and result.held_out is None
    # the friction the identified model carries is the plant's own term
    drive = result.scenario._built[0].drive
    np.testing.assert_allclose(drive.Fc, [result[f"Fc_{i}"].value for i in (1, 2, 3)])


def test_paper_arm_links_base_parameters(paper, tmp_path):
    """--links: the base inertial parameters and K, J, B from one stacked problem (the motor
    equations fix the scale the link equations alone leave free). K, J, B stay within their 95 %
    intervals. The base parameters only within their 99.9 % ones: the encoders' quantisation
    errors of a periodic excitation repeat every period, a correlation no residual-based
    covariance sees (on this log 3 of the 15 miss their 95 % interval, none its 99.9 %; with
    exact angles none misses; docs/identification.md)."""
    log = oracle.write_csv(paper, tmp_path / "log.csv")
    result = identify(log, "paper-sim1", links=True, validate=0.0)
    assert result.base is not None and result.base.size == 15
    assert_covered(result, PAPER_TRUTH)
    assert np.abs(_errors(result, PAPER_TRUTH, "K")).max() < 0.02
    assert np.abs(_errors(result, PAPER_TRUTH, "J")).max() < 0.05
    truth = {"beta": result.base_nominal}
    renamed = _Renamed(result, dict(zip((f"beta_{k + 1}" for k in range(result.base.size)), result.base.names)))
    assert _outside(renamed, truth, ("beta",), widen=3.29 / 1.96) == []
    # the masses' first moments that carry gravity, within 0.5 %
    for k, name in enumerate(result.base.names):
        if name.startswith(("link2.m ", "link3.mcx")):
            assert abs(result[name].value / result.base_nominal[k] - 1) < 0.005, name


class _Renamed:
    """A result whose base parameters answer to ``beta_k``."""

    def __init__(self, result, names: dict):
        self.result, self.names = result, names

    def __getitem__(self, name: str):
        return self.result[self.names.get(name, name)]


# --- the Panda, motor side only ------------------------------------------------------------------

def test_panda_motor_only_output_error(panda, tmp_path):
    """--motor-only: no link encoder; the output-error fit on the compiled engine, its Jacobian's
    columns in batches, from the rigid model's linear estimate. J and B of every joint within
    0.5 %, K within 3 % on joints 2-4 and 15 % on joint 1 (its spring carries no gravity); the
    wrist's springs are flagged (joint 7's deflection is about 2 encoder counts RMS), and every
    estimate not flagged lies within its 95 % interval."""
    log = oracle.write_csv(panda, tmp_path / "log.csv", columns=("theta", "tau_m"))
    scenario = load_scenario("panda-elastic")
    truth = _panda_truth(scenario._built[0])
    result = identify(log, scenario, motor_only=True, max_iterations=8)
    assert result.method == "output-error"
    flagged = {w.split(":")[0] for w in result.warnings}
    assert "K_7" in flagged and not flagged & {f"{k}_{i}" for k in "JB" for i in range(1, 8)}
    assert_covered(result, truth, ("J", "B"))
    assert_covered(result, truth, ("K",), joints=[i for i in range(7) if f"K_{i + 1}" not in flagged])
    assert np.abs(_errors(result, truth, "J")).max() < 0.005
    assert np.abs(_errors(result, truth, "B")).max() < 0.005
    assert np.abs(_errors(result, truth, "K")[1:4]).max() < 0.03
    assert abs(_errors(result, truth, "K")[0]) < 0.15
    cost = result.cost
    assert cost["iterations"] >= 1 and cost["records"] >= 21 * cost["iterations"]  # 21 columns per Jacobian
    segments = cost["simulations"] / cost["records"]  # each record: every 0.25 s segment of the fitted 7 s
    assert segments == int(segments) and 20 <= segments <= 28 and cost["wall_time"] > 0
    v = result.validation
    assert v is not None and v.q is None and "q" not in v.rms
    assert np.all(v.rms["theta"] * scenario._built[0].drive.r < 1e-3)  # under 1 mrad at the link, 1 s restarts


# --- bad input: one line, exit 2 -------------------------------------------------------------------

def _synthetic(samples: int = 3000, still: int | None = None) -> dict:
    """A smooth 3-joint log (not a physical one: for the checks that come before any fit)."""
    t = np.arange(samples) * 1e-3
    phase = np.array([0.0, 1.0, 2.0])
    wave = lambda f, a: a * np.sin(2 * np.pi * f * t[:, None] + phase)  # noqa: E731
    q = wave(0.7, 0.3) + wave(1.9, 0.1) + wave(3.1, 0.05)
    theta = (q + wave(1.3, 1e-3) + wave(0.4, 2e-3)) / 0.04
    tau = wave(0.9, 0.5) + wave(2.3, 0.2)
    if still is not None:  # a joint that never moves: its encoders read one count
        q[:, still], theta[:, still] = 0.1, 2.5
    return {"t": t, "q": q, "theta": theta, "tau_m": tau}


def _csv(tmp_path, log: dict, name: str = "log.csv", drop: str | None = None) -> str:
    path = oracle.write_csv(log, tmp_path / name)
    if drop is not None:
        lines = path.read_text().splitlines()
        col = lines[0].split(",").index(drop)
        path.write_text("\n".join(",".join(v for k, v in enumerate(line.split(",")) if k != col) for line in lines))
    return str(path)


def _cli_error(args) -> str:
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexjoint: error: "), res.output
    assert "Traceback" not in res.output
    return lines[0]


def _with(log: dict, **changes) -> dict:
    out = {k: np.array(v, dtype=float) for k, v in log.items()}
    for key, fn in changes.items():
        out[key] = fn(out[key])
    return out


def _set(a, index, value):
    a[index] = value
    return a


BAD_LOGS = {
    "missing column": (lambda: _synthetic(), "theta_2", "has no column theta_2"),
    "non-monotonic t": (lambda: _with(_synthetic(), t=lambda t: _set(t, 100, t[98])), None, "t decreases at row 101"),
    "duplicate t": (lambda: _with(_synthetic(), t=lambda t: _set(t, 100, t[99])), None, "t repeats at row 101"),
    "NaN row": (lambda: _with(_synthetic(), tau_m=lambda a: _set(a, (500, 1), np.nan)), None,
                "1 row(s) hold NaN or infinite values (first: row 501, t = 0.5 s, column tau_m_2)"),
    "too few samples": (lambda: _synthetic(150), None, "150 samples are too few for the derivative window"),
    "uneven sampling": (lambda: _with(_synthetic(), t=lambda t: np.where(np.arange(t.size) >= 1000, t + 4e-4, t)),
                        None, "t is not uniformly sampled"),
    "still joint": (lambda: _synthetic(still=2), None, "the data do not excite J_3, B_3"),
}


@pytest.mark.parametrize("case", list(BAD_LOGS))
def test_bad_logs_are_one_line_exit_2(tmp_path, case):
    make, drop, message = BAD_LOGS[case]
    line = _cli_error(["identify", _csv(tmp_path, make(), drop=drop), "--scenario", "paper-sim1",
                       "--out", str(tmp_path / "out"), "--validate", "0"])
    assert message in line, line
    assert line.startswith("flexjoint: error: DATA: "), line


@pytest.mark.parametrize("args, message", [
    (["--links", "--motor-only"], "--links: needs the link encoder"),
    (["--validate", "1.5"], "--validate: must be a fraction in [0, 1)"),
    (["--friction-velocity", "2"], "--friction-velocity: applies to --friction coulomb only"),
    (["--window", "-1"], "--window: must be a span > 0"),
    (["--cutoff", "900"], "--cutoff: must be between 0 and half the sample rate"),
])
def test_bad_options_are_one_line_exit_2(tmp_path, args, message):
    line = _cli_error(["identify", _csv(tmp_path, _synthetic()), "--scenario", "paper-sim1",
                       "--out", str(tmp_path / "out"), *args])
    assert message in line, line


def test_a_singular_regressor_names_what_it_cannot_tell_apart():
    from flexjoint.studies.identification.statistics import check_rank

    rng = np.random.default_rng(0)
    a = rng.normal(size=(200, 4))
    a[:, 3] = 2.0 * a[:, 1] - 0.5 * a[:, 2]  # B_2 = 2 J_2 - K_2 / 2 on these data
    with pytest.raises(InputError, match="J_2, K_2, B_2 cannot be told apart") as info:
        check_rank(a, ["J_1", "J_2", "K_2", "B_2"])
    assert info.value.field == "DATA" and "1 direction(s) unexcited" in str(info.value)
    assert check_rank(a[:, :3], ["J_1", "J_2", "K_2"]) < 10


def test_bad_data_paths_are_one_line_exit_2(tmp_path):
    assert "not found" in _cli_error(["identify", str(tmp_path / "none.csv"), "--scenario", "paper-sim1",
                                      "--out", str(tmp_path / "o")])
    (tmp_path / "log.txt").write_text("t,q_1\n0,0\n")
    assert "neither .csv nor .parquet" in _cli_error(["identify", str(tmp_path / "log.txt"), "--scenario",
                                                      "paper-sim1", "--out", str(tmp_path / "o")])
    (tmp_path / "folder").mkdir()
    assert "--scenario: is required" in _cli_error(["identify", str(tmp_path / "folder"), "--out", str(tmp_path / "o")])
    assert "without timeseries.csv" in _cli_error(["identify", str(tmp_path / "folder"), "--scenario", "paper-sim1",
                                                   "--out", str(tmp_path / "o")])
    (tmp_path / "bad.csv").write_text("t,q_1\n0,1,2\n")
    assert "cannot be read as csv" in _cli_error(["identify", str(tmp_path / "bad.csv"), "--scenario", "paper-sim1",
                                                  "--out", str(tmp_path / "o")])


# --- the regressor, against Pinocchio ----------------------------------------------------------------

@pytest.mark.parametrize("robot", ["paper", "panda"])
def test_regressor_and_base_parameters_match_pinocchio(robot):
    """Y(q, q', q'') phi and the base regressor Y_b beta give Pinocchio's inverse dynamics."""
    import pinocchio as pin

    from flexjoint.studies.identification.regressor import base_parameters, link_torques, regressor, standard_parameters
    from flexjoint.model.urdf import resolve

    name = {"paper": "paper-sim1", "panda": "panda-elastic"}[robot]
    scenario = load_scenario(name)
    rigid = scenario._built[0].rigid
    model = oracle.pinocchio_model(rigid, None if robot == "paper" else str(resolve(scenario.arm.urdf)))
    data = model.createData()
    rng = np.random.default_rng(4)
    q, dq, ddq = rng.uniform(-1.5, 1.5, (20, rigid.n)), rng.uniform(-2, 2, (20, rigid.n)), rng.uniform(-5, 5, (20, rigid.n))
    expected = np.array([pin.rnea(model, data, *x) for x in zip(q, dq, ddq)])
    scale = np.abs(expected).max()
    y = regressor(rigid, q, dq, ddq)
    assert np.abs(y @ standard_parameters(rigid) - expected).max() < 1e-10 * scale
    assert np.abs(link_torques(rigid, q, dq, ddq) - expected).max() < 1e-10 * scale
    base = base_parameters(rigid)
    assert np.abs(base.columns(y) @ base.of(standard_parameters(rigid)) - expected).max() < 1e-9 * scale
    assert base.size == {"paper": 15, "panda": 43}[robot]
    assert np.linalg.matrix_rank(base.columns(regressor(rigid, *(rng.uniform(-2, 2, (60, rigid.n)) for _ in range(3))))
                                 .reshape(-1, base.size)) == base.size


# --- excitation design --------------------------------------------------------------------------------

def test_excite_designs_a_fourier_scenario_within_the_limits(tmp_path):
    from flexjoint.studies.identification import excite

    design = excite("paper-sim1", period=4.0, harmonics=3, periods=2, q_range=0.5, dq_max=1.0, tau_max=8.0,
                    starts=1, max_iterations=15)
    assert design.condition_number <= design.start_condition and design.condition_number < 1e4
    ref = design.reference
    assert ref.harmonics == 3 and ref.period == 4.0
    samples = np.array([ref.derivatives(t, 2) for t in np.linspace(0.0, 4.0, 801)])
    start = load_scenario("paper-sim1")._built[2](0.0).q
    assert np.all(np.abs(samples[:, 0] - start) <= 0.5 + 1e-9) and np.abs(samples[:, 1]).max() <= 1.0 + 1e-9
    np.testing.assert_allclose(ref(0.0).q, start, atol=1e-12)  # starts where the scenario starts, at rest
    np.testing.assert_allclose(ref(0.0).dq, 0.0, atol=1e-12)
    np.testing.assert_allclose(ref(0.0).ddq, 0.0, atol=1e-12)
    path = design.write(tmp_path / "excite.toml")
    written = load_scenario(path)
    assert written.reference.kind == "fourier" and written.simulation.t_final == 8.0
    np.testing.assert_allclose(build(written)[2].derivatives(1.3, 4), ref.derivatives(1.3, 4), rtol=1e-12, atol=1e-14)


def test_excite_cli_and_its_errors(tmp_path):
    res = CliRunner().invoke(main, ["excite", "paper-sim1", "--out", str(tmp_path / "e.toml"), "--period", "4",
                                    "--harmonics", "2", "--starts", "1", "--q-range", "0.3", "--iterations", "10"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "condition number" in res.output and (tmp_path / "e.toml").is_file()
    assert "--harmonics: must be a whole number >= 2" in _cli_error(
        ["excite", "paper-sim1", "--out", str(tmp_path / "f.toml"), "--harmonics", "1"])
    assert "--q-range: must be > 0 rad" in _cli_error(
        ["excite", "paper-sim1", "--out", str(tmp_path / "f.toml"), "--q-range", "-1"])
