"""The nonlinear plant: its linearisation at hover is the paper's model; its file is checked."""

import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mutations import dump_toml, mutate_bytes, mutate_doc
from support import one_error, stderr_extras

from qpbench.cli import runner
from qpbench.cli.main import main
from qpbench.control.scenario import World
from qpbench.errors import ConfigError
from qpbench.run.cases import plan_cases
from qpbench.world.drone import POSITION, VELOCITY, DroneModel, S, U
from qpbench.world.plant import STEP_S, NonlinearPlant, PlantParameters
from qpbench.world.plant_file import bundled_plant_file, load_plant, parse_plant
from qpbench.world.sim import fly_lap
from qpbench.world.track_file import load_track

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MODEL = DroneModel.paper()
PRINTED = {(S.X1, S.TH1), (S.X2, S.TH2)}
"""Where the paper prints g h^2 / 2 = 0.0030665 as 0.0031 (4 decimals)."""


def jacobians(plant, x0, u0, eps=1e-6):
    """Central finite differences of one plant step at (x0, u0)."""
    def columns(f, z0):
        return np.stack([(f(z0 + e) - f(z0 - e)) / (2 * eps)
                         for e in np.eye(len(z0)) * eps], axis=1)
    return (columns(lambda x: plant.step(x, u0), x0),
            columns(lambda u: plant.step(x0, u), u0))


@pytest.mark.parametrize("substeps", [1, 4])
def test_the_linearisation_at_hover_is_the_papers_model(substeps):
    plant = NonlinearPlant(MODEL, PlantParameters(substeps=substeps))
    hover = MODEL.hover_input
    assert np.abs(plant.step(np.zeros(10), hover)).max() < 1e-12  # an equilibrium
    A, B = jacobians(plant, np.zeros(10), hover)
    assert np.abs(B - MODEL.B).max() < 1e-8
    exact = np.ones_like(A, dtype=bool)
    for row, col in PRINTED:
        exact[row, col] = False
        assert A[row, col] == pytest.approx(plant.params.gravity * STEP_S ** 2 / 2, abs=1e-8)
        assert abs(A[row, col] - MODEL.A[row, col]) < 5e-5  # the paper's printed digits
    assert np.abs(A - MODEL.A)[exact].max() < 1e-8


def test_with_drag_one_step_is_the_exact_flow_to_rk4s_accuracy():
    """Constant thrust, linear drag: the step against the matrix exponential of the ODE."""
    params = PlantParameters(drag=(0.4, 0.2, 0.1), thrust_map_error=0.1)
    plant = NonlinearPlant(MODEL, params)
    x = np.zeros(10)
    x[VELOCITY] = [12.0, -5.0, 3.0]
    x[S.TH1], x[S.TH2] = 0.3, -0.2
    u = np.array([0.0, 0.0, 16.0])
    thrust = plant._thrust(x, u) - [0.0, 0.0, params.gravity]
    ode = np.zeros((7, 7))  # (p, v, 1): p' = v, v' = -D v + a
    ode[0:3, 3:6] = np.eye(3)
    ode[3:6, 3:6] = -np.diag(params.drag)
    ode[3:6, 6] = thrust
    flow = scipy.linalg.expm(ode * STEP_S) @ np.r_[x[POSITION], x[VELOCITY], 1.0]
    step = plant.step(x, u)
    assert np.abs(step[POSITION] - flow[0:3]).max() < 1e-10
    assert np.abs(step[VELOCITY] - flow[3:6]).max() < 1e-10
    assert np.array_equal(step[[S.TH1, S.DTH1]], (MODEL.A @ x + MODEL.B @ u)[[S.TH1, S.DTH1]])


states = st.lists(st.floats(-0.7, 0.7), min_size=10, max_size=10)
inputs = st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(0, 20))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(x=states, u=inputs, substeps=st.integers(1, 4),
       drag=st.tuples(*[st.floats(0, 2)] * 3), error=st.floats(-0.3, 0.3))
def test_linearise_is_the_steps_exact_jacobian_and_value(x, u, substeps, drag, error):
    """About any state and input: the Jacobians of :meth:`step` and its value there."""
    x, u = np.array(x), np.array(u)
    plant = NonlinearPlant(MODEL, PlantParameters(drag=drag, thrust_map_error=error,
                                                  substeps=substeps, max_thrust=40.0))
    A, B, c = plant.linearise(x[None], u[None])
    fd_A, fd_B = jacobians(plant, x, u)
    assert np.allclose(A[0], fd_A, atol=1e-7) and np.allclose(B[0], fd_B, atol=1e-7)
    assert np.allclose(A[0] @ x + B[0] @ u + c[0], plant.step(x, u), atol=1e-12)
    A_mask, B_mask = plant.jacobian_pattern()
    assert not np.any((A[0] != 0) & ~A_mask) and not np.any((B[0] != 0) & ~B_mask)


def test_linearise_at_hover_is_the_models_step():
    """At hover with no error and no drag the Jacobians are the paper's (as it prints them)."""
    plant = NonlinearPlant(MODEL)
    A, B, c = plant.linearise(np.zeros((3, 10)), np.tile(MODEL.hover_input, (3, 1)))
    for k in range(3):
        off = np.abs(A[k] - MODEL.A) > 1e-12
        assert {tuple(i) for i in np.argwhere(off)} <= PRINTED
        assert np.allclose(B[k], MODEL.B, atol=1e-15)
        off = np.flatnonzero(np.abs(c[k] - MODEL.C) > 1e-12)  # the paper's -0.0031 of x3
        assert off.tolist() == [S.X3] and c[k][S.X3] == pytest.approx(-0.2453 * STEP_S / 2)


def test_the_bounds_are_a_flyable_box():
    bounds = PlantParameters(max_tilt=0.4, max_tilt_rate=3.0, max_thrust=18.0).bounds
    assert bounds.x_hi[S.TH1] == bounds.x_hi[S.TH2] == 0.4 == -bounds.x_lo[S.TH2]
    assert bounds.x_hi[S.DTH1] == bounds.x_hi[S.DTH2] == 3.0
    assert bounds.u_lo[U.THRUST] == 0.0 and bounds.u_hi[U.THRUST] == 18.0
    assert bounds.x_hi[S.X1] == 200.0 and bounds.u_hi[U.PITCH] == 15.0


@pytest.mark.parametrize("tilt, thrust", [(0.6, 20.0), (0.5, 15.0), (1.5, 1000.0)])
def test_a_tilt_at_which_full_thrust_cannot_hold_altitude_is_refused(tilt, thrust):
    with pytest.raises(ValueError, match="holding altitude with a 5% margin"):
        PlantParameters(max_tilt=tilt, max_thrust=thrust)


def test_the_thrust_turns_with_the_actual_attitude():
    plant = NonlinearPlant(MODEL)
    x = np.zeros(10)
    x[S.TH1] = np.pi / 2  # pitched on its side: no lift at all
    u = np.zeros(3)
    u[U.THRUST] = 10.0
    a = plant._thrust(x, u)
    assert a == pytest.approx([7.0, 0.0, 0.0], abs=1e-12)
    x[S.TH1], x[S.TH2] = 0.0, 0.5
    assert plant._thrust(x, u) == pytest.approx([0.0, 7 * np.sin(0.5), 7 * np.cos(0.5)])
    weaker = NonlinearPlant(MODEL, PlantParameters(thrust_map_error=-0.03))
    assert np.linalg.norm(weaker._thrust(x, u)) == pytest.approx(0.97 * 7.0)


def test_a_plant_stepped_lap_is_the_models_lap_when_the_plant_is_the_model():
    """The simulation's other-plant path, with the model as the plant: the very same lap."""
    world = World(load_track("loop"))
    direct = world.lqr_lap
    through = fly_lap(world.model, world.waypoints, world.lqr_controller(),
                      extra_steps=world.K + world.N, plant=world.model)
    assert through.steps == direct.steps
    assert np.array_equal(through.log.x, direct.log.x)
    assert np.array_equal(through.log.u, direct.log.u)


def test_the_nonlinear_plant_is_in_the_case_identity_and_the_world():
    cases = plan_cases(["lqr", "lmpc"], ["piqp"], ["hot"], ["default"], ["safe"], "paper",
                       plant="nonlinear")
    assert [c.id for c in cases] == ["lqr/nonlinear", "lmpc/piqp/hot/default/safe/nonlinear"]
    plant = load_plant("nonlinear", MODEL)
    world = World(load_track("loop"), plant=plant)
    assert world.lqr_lap.log.x.shape[0] > 1 and world.plant is plant
    assert load_plant("affine", MODEL) is None


def test_the_bundled_file_is_documented_and_valid():
    text = bundled_plant_file()
    params = parse_plant(text, "'nonlinear'")
    assert params.drag == (0.05, 0.05, 0.05) and params.thrust_map_error == -0.03
    assert params.gravity == pytest.approx(0.2453 / STEP_S)
    for key in ("gravity", "thrust_gain", "thrust_map_error", "drag", "substeps", "max_tilt",
                "max_tilt_rate", "max_thrust"):
        assert f"\n{key} = " in text


GOOD = bundled_plant_file()


@pytest.mark.parametrize("edit, fragment", [
    (("substeps = 2", "substeps = 0"), "substeps must be 1 to 100, got 0"),
    (("substeps = 2", "substeps = 2.5"), "'substeps' must be a whole number"),
    (("thrust_map_error = -0.03", "thrust_map_error = 0.9"), "thrust_map_error must be in"),
    (("thrust_map_error = -0.03", "thrust_map_error = true"), "must be a number, got bool"),
    (("drag = [0.05, 0.05, 0.05]", "drag = [0.05, 0.05]"), "array of three numbers"),
    (("drag = [0.05, 0.05, 0.05]", "drag = [0.05, -1, 0.05]"), "drag must be three numbers"),
    (("gravity = 9.812", "gravity = nan"), "must be finite"),
    (("gravity = 9.812", "gravity = 9.812\nmass = 1.0"), "unknown key(s) ['mass']"),
    (("gravity = 9.812", ""), "missing gravity"),
    (("max_tilt = 0.5", ""), "missing max_tilt"),
    (("max_tilt = 0.5", "max_tilt = 0.7"), "needs 10.3"),
    (("max_thrust = 20.0", "max_thrust = -1"), "max_thrust must be in (0, 1000]"),
    (("max_tilt_rate = 5.0", "max_tilt_rate = inf"), "must be finite"),
    (("gravity = 9.812", "gravity = "), "not valid TOML"),
])
def test_a_malformed_plant_file_is_one_line_naming_it(capsys, tmp_path, edit, fragment):
    path = tmp_path / "plant.toml"
    path.write_text(GOOD.replace(*edit))
    with pytest.raises(ConfigError, match="plant file"):
        parse_plant(path.read_text(), repr(str(path)))
    one_error(capsys, ["--plant", "nonlinear", "--plant-file", str(path), "--out",
                       str(tmp_path / "o")], "plant file", str(path), fragment)


def test_bad_plant_options_are_one_line(capsys, tmp_path):
    out = ["--out", str(tmp_path / "o")]
    one_error(capsys, ["--plant", "rigid", *out], "unknown plant 'rigid'",
              "affine, nonlinear")
    one_error(capsys, ["--plant-file", str(tmp_path / "x.toml"), *out],
              "--plant-file is the nonlinear plant's")
    one_error(capsys, ["--plant", "nonlinear", "--plant-file", str(tmp_path / "none.toml"),
                       *out], "cannot read")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe")
    one_error(capsys, ["--plant", "nonlinear", "--plant-file", str(tmp_path / "bin.toml"),
                       *out], "not UTF-8")
    (tmp_path / "big.toml").write_bytes(b"#" * (1 << 17))
    one_error(capsys, ["--plant", "nonlinear", "--plant-file", str(tmp_path / "big.toml"),
                       *out], "larger than")


class Planned(Exception):
    """Raised where ``run`` would start flying: the options got that far without an error."""


def _planned(*args, **kwargs):
    raise Planned


PLANT_KEYS = {"gravity", "thrust_gain", "thrust_map_error", "drag", "substeps", "max_tilt",
              "max_tilt_rate", "max_thrust"}


@settings(max_examples=25, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_plant_files_are_one_line_or_fly(capsys, monkeypatch, data):
    """Mutated plant files, as the track files are fuzzed: exit 2 and one line, or valid."""
    monkeypatch.setattr(runner, "World", _planned)
    raw = GOOD.encode()
    if data.draw(st.booleans()):
        mutated = dump_toml(mutate_doc(data, tomllib.loads(GOOD), nulls=False,
                                       focus=PLANT_KEYS))
    else:
        mutated = mutate_bytes(data, raw)
    with tempfile.TemporaryDirectory(prefix="qpbench-fuzz-") as tmp:
        path = Path(tmp) / "plant.toml"
        path.write_bytes(mutated)
        capsys.readouterr()
        with stderr_extras() as extras:
            try:
                code = main(["--plant", "nonlinear", "--plant-file", str(path),
                             "--controllers", "lqr", "--out", str(Path(tmp) / "run")])
            except Planned:
                code = 0
        err = capsys.readouterr().err.splitlines()
        assert code in (0, 2), err
        if code == 2:
            assert len(err) == 1 and err[0].startswith("qpbench: error: "), err
            assert not extras, extras
