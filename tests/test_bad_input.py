"""Bad input: every command and public entry point refuses it in one line, never a traceback.

Two parts (docs/reliability.md, "Bad input"):

* one explicit test per case of a list of known bad inputs (a traceback, a hang, a silent
  acceptance or a silent change of the physics without the validation layer);
* property-based tests (hypothesis, derandomized, bounded examples) that drive the CLI's
  parser with generated bad values for each option of each command, and the public API with
  generated bad values of each field.  The heavy engines (simulation, solver, cross-
  validation, HTML export) are replaced by a stub that records the validated request, so a
  value that passes the checks is shown to reach the engine finite and in range, and the
  suite stays fast.
"""

from __future__ import annotations

import contextlib
import io
import math
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qm_pin.infra import checks
from qm_pin import cli
from qm_pin.model import newton_euler as NE
from qm_pin.infra.errors import InputError, InputTypeError, ParameterError, QmPinError
from qm_pin.model.params import TABLE_II, Params

SETTINGS = settings(derandomize=True, database=None, max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


class Accepted(BaseException):
    """Raised by the engine stubs: the request passed every check (not an Exception, so that
    the CLI's guard does not turn it into an exit status)."""

    def __init__(self, request):
        super().__init__("accepted")
        self.request = request


def run_cli(argv: list[str]) -> tuple[int | None, str, object]:
    """(exit status or None if the engine stub was reached, stderr, the accepted request)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return cli.main(argv), err.getvalue(), None
        except SystemExit as exc:  # argparse
            return int(exc.code), err.getvalue(), None
        except Accepted as acc:
            return None, err.getvalue(), acc.request


def assert_clean_refusal(argv: list[str], *words: str) -> str:
    rc, err, _ = run_cli(argv)
    assert rc == 2, (argv, rc, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def install_stubs(monkeypatch) -> None:
    """Replace the heavy engines by stubs that run the engines' own entry checks."""
    import ocp.run
    import qm_pin.sim
    import qm_pin.validation.hand_model
    import qm_pin.viewer

    def fake_simulate(cfg, progress=False):
        qm_pin.sim.api.check_memory(cfg)
        raise Accepted(cfg)

    def fake_optimize(pb, solver="auto", out_dir="optimize_out", method="shooting",
                      max_iter=300, html=True, ee_tolerance=1e-3, hard_target=False):
        ocp.run.check_request(pb, solver, out_dir, method, max_iter, html, ee_tolerance)
        raise Accepted(pb)

    def fake_validate(samples=1000, seed=0, params=TABLE_II):
        raise Accepted(qm_pin.validation.hand_model.check_sampling(samples, seed, params))

    def fake_export(results, html_path, speed=1.0, fps=30.0, params=TABLE_II, frames=False):
        raise Accepted(qm_pin.viewer.results.check_playback(speed, fps))

    def fake_configuration_html(q, html_path, params=TABLE_II, frames=False):
        raise Accepted(q)

    monkeypatch.setattr(qm_pin.sim, "simulate", fake_simulate)
    monkeypatch.setattr(ocp.run, "optimize", fake_optimize)
    monkeypatch.setattr(qm_pin.validation.hand_model, "run", fake_validate)
    monkeypatch.setattr(qm_pin.viewer, "export_html", fake_export)
    monkeypatch.setattr(qm_pin.viewer, "configuration_html", fake_configuration_html)


@pytest.fixture
def stubs(monkeypatch):
    install_stubs(monkeypatch)
    return monkeypatch


@pytest.fixture
def motion_npz(tmp_path):
    path = tmp_path / "motion.npz"
    t = np.linspace(0.0, 2.0, 101)
    q = np.tile([0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], (101, 1))
    np.savez_compressed(path, t=t, q=q)
    return path


# ======================================================================= the known bad inputs
@pytest.mark.parametrize("argv,words", [
    (["validate", "--samples", "1e9"], ["--samples", "<= 1000000"]),
    (["validate", "--samples", "1000000000"], ["--samples", "<= 1000000"]),
    (["validate", "--seed", "-1"], ["--seed", ">= 0"]),
    (["simulate", "--dt", "1e-9"], ["--dt", ">= 1e-06"]),
    (["simulate", "--t-final", "1e300"], ["--t-final", "<= 10000"]),
    (["simulate", "--duration", "1e300"], ["--duration", "<= 10000"]),
    (["simulate", "--control-every", "1000000"], ["--control-every", "<= 20"]),
    (["simulate", "--dt", "1e-6", "--t-final", "9000"], ["would take", "ceiling"]),
    (["simulate", "--engine", "casadi", "--integrator", "adaptive"], ["engine 'pinocchio'"]),
    (["optimize", "--tilt-max", "-10"], ["--tilt-max", "> 0"]),
    (["optimize", "--knots", "20000"], ["--knots", "<= 1000"]),
    (["optimize", "--knots", "2.5"], ["--knots", "not an integer"]),
    (["optimize", "--xy-feedback", "1", "1"], ["--xy-feedback", "--track"]),
    (["optimize", "--transcription", "collocation", "--solver", "gn"], ["gn", "collocation"]),
    (["view", "--th1", "nan", "--html", "x.html"], ["--th1", "finite"]),
    (["view", "--pitch", "inf", "--html", "x.html"], ["--pitch", "finite"]),
    (["view", "--host", "999.1.1.1"], ["--host", "does not resolve"]),
    (["optimize", "--vehicle", "borinot", "--knots", "20000"], ["--knots", "<= 1000"]),
    (["optimize", "--vehicle", "borinot", "--target", "1e300", "0", "0"], ["--target"]),
])
def test_issue_cases_are_refused_in_one_line(argv, words, stubs, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_clean_refusal(argv, *words)


@pytest.mark.parametrize("option,value", [("--fps", "1e12"), ("--speed", "1e-300")])
def test_view_absurd_playback_is_refused_before_any_allocation(option, value, motion_npz,
                                                               tmp_path):
    assert_clean_refusal(["view", str(motion_npz), option, value, "--html",
                          str(tmp_path / "x.html")], option)


def test_view_keyframe_ceiling(motion_npz, tmp_path):
    # 2 s at speed 1e-3 is 2000 s of playback: 4.8e5 keyframes at 240 fps.
    assert_clean_refusal(["view", str(motion_npz), "--speed", "1e-3", "--fps", "240",
                          "--html", str(tmp_path / "x.html")], "keyframes", "ceiling")


def test_view_corrupted_npz(motion_npz, tmp_path):
    data = bytearray(motion_npz.read_bytes())
    with zipfile.ZipFile(motion_npz) as z:  # damage the compressed bytes of 'q'
        info = z.getinfo("q.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 10
    data[start:start + 40] = b"\x00" * 40
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(data))
    assert_clean_refusal(["view", str(bad), "--html", str(tmp_path / "x.html")],
                         "not a readable NumPy .npz")
    half = tmp_path / "half.npz"
    half.write_bytes(motion_npz.read_bytes()[:200])
    assert_clean_refusal(["view", str(half), "--html", str(tmp_path / "x.html")],
                         "not a readable NumPy .npz")


def test_simconfig_wrong_types_raise_at_the_call():
    from qm_pin.sim import SimConfig, simulate

    with pytest.raises(InputTypeError, match="t_start must be a number"):
        SimConfig(t_start="a")
    with pytest.raises(InputTypeError, match="params must be a qm_pin.model.params.Params"):
        SimConfig(params="table")
    with pytest.raises(TypeError, match="cfg must be a qm_pin.sim.SimConfig"):
        simulate("nonsense")
    with pytest.raises(InputTypeError, match="control_every must be an integer"):
        SimConfig(control_every=2.5)
    with pytest.raises(InputError, match="control_every must be >= 1 and <= 20"):
        SimConfig(control_every=1_000_000)


def test_problem_knots_must_be_an_integer():
    from ocp import EndEffectorTarget, Problem

    with pytest.raises(InputTypeError, match="knots must be an integer"):
        Problem(targets=(EndEffectorTarget((0.0, 0.0, 0.3)),), knots=2.5)
    with pytest.raises(QmPinError, match="knots must be >= 2 and <= 1000"):
        Problem(targets=(EndEffectorTarget((0.0, 0.0, 0.3)),), knots=20000)


def test_optimize_auto_solver_honours_collocation():
    """'auto' picked the gn solver for a shooting-only problem and dropped collocation."""
    from ocp.canonical import canonical
    from ocp.run import choose_solver

    pb = canonical(knots=10)
    assert choose_solver(pb, "auto", "shooting") == "gn"
    assert choose_solver(pb, "auto", "collocation") == "ipopt"


def test_simulate_routes_adaptive_to_the_engine_that_honours_it(stubs, tmp_path):
    """--integrator adaptive needs the Python loop; a payload is a plant input of the compiled
    loop (qm_pin.sim.plant.plant_inputs), so it stays there."""
    rc, err, cfg = run_cli(["simulate", "--out", str(tmp_path / "o"), "--integrator",
                            "adaptive"])
    assert rc is None, err
    assert cfg.engine == "pinocchio"
    rc, err, cfg = run_cli(["simulate", "--out", str(tmp_path / "o"), "--payload", "0.2"])
    assert rc is None, err
    assert cfg.engine == "casadi" and cfg.payload == 0.2
    rc, err, cfg = run_cli(["simulate", "--out", str(tmp_path / "o")])
    assert cfg.engine == "casadi" and cfg.payload == 0.0


def test_thruster_files_without_thrusters_or_binary(tmp_path):
    from qm_pin.model.thrusters import layout_from_toml

    cases = {"empty.toml": b"", "none.toml": b"name = 'x'\nthruster = []\n",
             "rows.toml": b"thruster = [1, 2]\n", "bin.toml": b"\xff\xfe\x00garbage",
             "latin.toml": "name = 'h\u00e9xa'\n".encode("latin-1")}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ParameterError):
            layout_from_toml(tmp_path / name)


def test_binary_parameter_and_urdf_files(tmp_path):
    from qm_pin.infra.errors import ModelError
    from qm_pin.model.robot import load_urdf_file

    path = tmp_path / "bin"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    with pytest.raises(ParameterError, match="binary file"):
        Params.from_toml(path)
    with pytest.raises(ModelError, match="binary file"):
        load_urdf_file(path)
    path.write_bytes("m = 0.5 # \u00e9".encode("latin-1"))
    with pytest.raises(ParameterError, match="not UTF-8"):
        Params.from_toml(path)
    assert_clean_refusal(["urdf", "--params", str(path), "--out", str(tmp_path / "x.urdf")],
                         "not UTF-8")
    assert_clean_refusal(["urdf", "--params", "/dev/zero", "--out", str(tmp_path / "x.urdf")],
                         "not a regular file")
    assert_clean_refusal(["urdf", "--params", str(tmp_path), "--out", str(tmp_path / "x.urdf")],
                         "is a folder")


@pytest.mark.parametrize("field", ["m", "Ix", "L2", "b", "g", "W_max"])
def test_params_of_1e300_are_refused(field):
    with pytest.raises(ParameterError, match=f"'{field}' must be <="):
        TABLE_II.replace(**{field: 1e300})
    with pytest.raises(ParameterError, match=f"'{field}' must be finite"):
        TABLE_II.replace(**{field: 10 ** 400})


def test_newton_euler_arrays_of_the_wrong_length():
    q, v = np.zeros(9), np.zeros(8)
    q[6] = 1.0
    with pytest.raises(InputError, match="q must be 9 numbers"):
        NE.inverse_dynamics_exact(TABLE_II, q[:3], v, v)
    with pytest.raises(InputError, match="a must be 8 numbers"):
        NE.interaction_wrench_exact(TABLE_II, q, v, v[:7])
    with pytest.raises(InputError, match="xdd must be finite"):
        NE.inverse_dynamics_paper(TABLE_II, v, v, np.full(8, np.nan))
    with pytest.raises(InputTypeError, match="p must be a qm_pin.model.params.Params"):
        NE.interaction_wrench_paper("table", v, v, v)
    assert np.all(np.isfinite(NE.inverse_dynamics_exact(TABLE_II, q, v, v)))


def test_dynamics_functions_check_their_arguments():
    from qm_pin.model import dynamics

    with pytest.raises(InputTypeError, match="p must be"):
        dynamics.exact_functions({"m": 1.0})
    with pytest.raises(InputError, match="variant must be one of exact, paper"):
        dynamics.functions("exactly")


@pytest.mark.parametrize("make,words", [
    (lambda d: ["simulate", "--out", str(d / "file")], "is not a folder"),
    (lambda d: ["optimize", "--out", str(d / "file")], "is not a folder"),
    (lambda d: ["validate", "--json", str(d)], "is a folder"),
    (lambda d: ["validate", "--json", str(d / ("n" * 300))], "at most"),
    (lambda d: ["simulate", "--out", "/proc/qm-pin-out"], "not writable"),
    (lambda d: ["urdf", "--out", str(d / "file" / "x.urdf")], "not a folder"),
    (lambda d: ["view", "--html", str(d)], "is a folder"),
])
def test_output_paths_are_checked_before_any_work(make, words, stubs, tmp_path):
    (tmp_path / "file").write_text("x")
    assert_clean_refusal(make(tmp_path), words)


def test_memory_ceiling_says_how_much_is_needed(stubs, monkeypatch, tmp_path):
    monkeypatch.setattr(checks, "available_memory", lambda: 10 * 2 ** 20)  # 10 MiB free
    line = assert_clean_refusal(["validate", "--samples", "10000"], "would need", "MiB")
    assert "ceiling is 0.5 of the 10 MiB" in line
    assert_clean_refusal(["simulate", "--t-final", "100", "--out", str(tmp_path)],
                         "would need", "ceiling")


def test_cli_guard_shows_a_bug_in_one_line_with_exit_1(monkeypatch):
    import qm_pin.commands.urdf as urdf_command

    def broken(args):
        raise IndexError("index 3 is out of bounds")

    monkeypatch.setattr(urdf_command, "run", broken)
    rc, err, _ = run_cli(["urdf"])
    assert rc == 1
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "internal error: IndexError" in err and "bug" in err


def test_parser_errors_are_one_line():
    assert_clean_refusal(["simulate", "--controller", "pid"], "invalid choice")
    assert_clean_refusal(["nonsense"], "invalid choice")


# ============================================================================ properties
BAD_NUMBERS = ["nan", "inf", "-inf", "1e300", "-1e300", "1e-300", "-1", "0", "abc", "",
               "1e9", "2.5", "-0.5", "99999999999999999999"]


def _option_values(draw_from: list[str]):
    return st.one_of(st.sampled_from(draw_from),
                     st.floats(allow_nan=True, allow_infinity=True).map(repr),
                     st.integers(-10 ** 12, 10 ** 12).map(str))


SIM_OPTIONS = ["--duration", "--t-start", "--t-final", "--dt", "--control-every",
               "--xy-feedback", "--motor-lag", "--payload", "--rate-jump-window"]


def _check_outcome(argv, rc, err, request) -> None:
    assert "Traceback" not in err, err
    if request is None:
        assert rc == 2, (argv, rc, err)
        assert len(err.strip().splitlines()) == 1, err


@SETTINGS
@given(option=st.sampled_from(SIM_OPTIONS), value=_option_values(BAD_NUMBERS))
def test_simulate_options_property(tmp_path_factory, option, value):
    from qm_pin.sim import SimConfig

    out = tmp_path_factory.mktemp("sim")
    values = [value, "1"] if option == "--xy-feedback" else [value]
    argv = ["simulate", "--out", str(out), option, *values]
    with pytest.MonkeyPatch.context() as mp:
        install_stubs(mp)
        rc, err, cfg = run_cli(argv)
    _check_outcome(argv, rc, err, cfg)
    if cfg is not None:  # accepted: every number finite and in the documented range
        assert isinstance(cfg, SimConfig)
        for name in ("duration", "t_start", "t_final", "dt", "payload", "rate_jump_window"):
            assert math.isfinite(getattr(cfg, name))
        assert 1e-6 <= cfg.dt <= 0.05 and cfg.t_final / cfg.dt <= 1e7


OPT_OPTIONS = ["--horizon", "--knots", "--thrust-max", "--tilt-max", "--floor", "--max-iter",
               "--target", "--orientation", "--via"]


@SETTINGS
@given(option=st.sampled_from(OPT_OPTIONS), value=_option_values(BAD_NUMBERS))
def test_optimize_options_property(tmp_path_factory, option, value):
    out = tmp_path_factory.mktemp("opt")
    n = {"--target": 3, "--orientation": 3, "--via": 4}.get(option, 1)
    values = [value] + ["0.5"] * (n - 1)
    if option == "--via":
        values = ["1.0", value, "0.0", "0.0"]
    argv = ["optimize", "--out", str(out), "--no-html", option, *values]
    with pytest.MonkeyPatch.context() as mp:
        install_stubs(mp)
        rc, err, pb = run_cli(argv)
    _check_outcome(argv, rc, err, pb)
    if pb is not None:
        assert 2 <= pb.knots <= 1000 and 0 < pb.horizon <= 100
        for t in pb.targets:
            assert np.all(np.isfinite(t.position))


VIEW_OPTIONS = ["--speed", "--fps", "--port", "--th1", "--th2", "--roll", "--pitch", "--yaw"]


@SETTINGS
@given(option=st.sampled_from(VIEW_OPTIONS), value=_option_values(BAD_NUMBERS))
def test_view_options_property(tmp_path_factory, option, value):
    out = tmp_path_factory.mktemp("view") / "x.html"
    argv = ["view", "--html", str(out), option, value]
    with pytest.MonkeyPatch.context() as mp:
        install_stubs(mp)
        rc, err, request = run_cli(argv)
    _check_outcome(argv, rc, err, request)
    if request is not None:
        assert np.all(np.isfinite(np.asarray(request, dtype=float)))


@SETTINGS
@given(option=st.sampled_from(["--samples", "--seed"]), value=_option_values(BAD_NUMBERS))
def test_validate_options_property(option, value):
    argv = ["validate", option, value]
    with pytest.MonkeyPatch.context() as mp:
        install_stubs(mp)
        rc, err, request = run_cli(argv)
    _check_outcome(argv, rc, err, request)
    if request is not None:
        samples, seed = request
        assert 1 <= samples <= 1_000_000 and 0 <= seed < 2 ** 32


BAD_VALUES = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, -1.0, 0.0, 2.5, True,
                     None, "a", "1.0", [1.0, 2.0], (math.nan, 1.0), 10 ** 400, -(10 ** 9)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10 ** 10, 10 ** 10))

SIM_FIELDS = ["scenario", "controller", "duration", "t_start", "t_final", "dt",
              "control_every", "integrator", "adaptive_tol", "engine", "start", "xy_feedback",
              "saturation", "motor_lag", "payload", "rate_jumps", "hold_lead",
              "rate_jump_window", "settle", "tilt_min", "chunk", "gains", "params"]


@SETTINGS
@given(field=st.sampled_from(SIM_FIELDS), value=BAD_VALUES)
def test_simconfig_property(field, value):
    from qm_pin.sim import SimConfig

    try:
        cfg = SimConfig(**{field: value})
    except (QmPinError, ValueError, TypeError) as exc:
        assert isinstance(exc, QmPinError), repr(exc)
        assert field in str(exc) or "engine" in str(exc), str(exc)
        assert "\n" not in str(exc)
        return
    value = getattr(cfg, field)
    if isinstance(value, float):
        assert math.isfinite(value)


PARAM_FIELDS = list(TABLE_II.as_dict())


@SETTINGS
@given(field=st.sampled_from(PARAM_FIELDS), value=BAD_VALUES)
def test_params_property(field, value):
    try:
        p = TABLE_II.replace(**{field: value})
    except ParameterError as exc:
        assert f"'{field}'" in str(exc) or "triangle" in str(exc)
        return
    assert all(math.isfinite(x) and abs(x) <= 1e6 for x in p.as_dict().values())


PROBLEM_FIELDS = ["horizon", "knots", "params", "x0", "weights", "bounds", "step",
                  "stationary_final", "free_time", "time_bounds"]


@SETTINGS
@given(field=st.sampled_from(PROBLEM_FIELDS), value=BAD_VALUES)
def test_problem_property(field, value):
    from ocp import EndEffectorTarget, Problem

    try:
        pb = Problem(targets=(EndEffectorTarget((0.0, 0.0, 0.3)),), **{field: value})
    except QmPinError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(pb.knots, int) and 2 <= pb.knots <= 1000


@SETTINGS
@given(n=st.integers(0, 12), fill=st.sampled_from([0.0, math.nan, math.inf]),
       which=st.sampled_from(["q", "v", "a"]))
def test_newton_euler_property(n, fill, which):
    arrays = {"q": np.r_[np.zeros(6), 1.0, 0.0, 0.0], "v": np.zeros(8), "a": np.zeros(8)}
    arrays[which] = np.full(n, fill)
    good = n == len(np.zeros(9 if which == "q" else 8)) and fill == 0.0
    if which == "q" and good:
        arrays["q"][6] = 1.0
    try:
        tau = NE.inverse_dynamics_exact(TABLE_II, arrays["q"], arrays["v"], arrays["a"])
    except InputError as exc:
        assert not good and str(exc).startswith(which)
        return
    assert good and np.all(np.isfinite(tau))


def test_api_writers_check_their_paths(tmp_path):
    from qm_pin.model.urdf import generate_urdf, write_urdf

    with pytest.raises(InputError, match="path: .* is a folder"):
        write_urdf(tmp_path)
    with pytest.raises(InputTypeError, match="p must be a qm_pin.model.params.Params"):
        generate_urdf({"m": 0.5})
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        write_urdf(tmp_path / "file" / "x.urdf")


def test_checks_module_units():
    import argparse

    assert checks.arg_int()("1e9") == 10 ** 9 and checks.arg_int()("-3") == -3
    for text in ("2.5", "1e400", "nan", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            checks.arg_int()(text)
    with pytest.raises(argparse.ArgumentTypeError, match=r"must be > 0 and < 1, got '1'"):
        checks.arg_float(0, 1, lo_open=True, hi_open=True)("1")
    assert checks.arg_float(0, 1)("1") == 1.0
    with pytest.raises(InputTypeError, match="n must be an integer"):
        checks.integer("n", True)
    with pytest.raises(InputTypeError, match="x must be a number"):
        checks.number("x", np.bool_(True))
    assert checks.integer("n", np.int64(3), 1, 3) == 3
    with pytest.raises(InputError, match="x must be >= 1 m, got 0.5"):
        checks.number("x", 0.5, 1, unit="m")
    assert checks.format_bytes(3 * 2 ** 30) == "3 GiB"
    assert checks.available_memory() > 0
    with pytest.raises(InputError, match="would take 2e\\+07 steps; the ceiling is 1e\\+07"):
        checks.check_steps("a run", 2e7, 10_000_000)


@SETTINGS
@given(data=st.one_of(st.binary(max_size=200),
                      st.text(max_size=200).map(lambda t: t.encode("utf-8")),
                      st.sampled_from([b"m = 1e300\n", b"g = nan\n", b"[params]\nm = 'x'\n",
                                       b"m = [1, 2]\n", b"params = 3\n", b"\xef\xbb\xbfm = 1\n"])))
def test_file_readers_property(tmp_path_factory, data):
    """Any bytes as a parameter, thruster or URDF file: a result or one clean error."""
    from qm_pin.infra.errors import ModelError
    from qm_pin.model.thrusters import layout_from_toml
    from qm_pin.model.robot import load_urdf_file

    path = tmp_path_factory.mktemp("files") / "f"
    path.write_bytes(data)
    for read, error in ((Params.from_toml, ParameterError),
                        (layout_from_toml, ParameterError), (load_urdf_file, ModelError)):
        try:
            read(path)
        except error as exc:
            assert "\n" not in str(exc).strip(), str(exc)


# ============================================================================ wrong file types
THRUSTER = """
[[thruster]]
position = [0.2, 0.0, 0.0]
axis = [0.0, 0.0, 1.0]
spin = {spin}
c_f = {c_f}
c_m = 1e-7
f_min = 0.0
f_max = 10.0
"""


@pytest.mark.parametrize("spin,c_f,words", [
    ("1.5", "1e-5", ["thruster 1", "spin must be +1", "or -1", "1.5"]),
    ("true", "1e-5", ["spin must be +1", "True"]),
    ('"1"', "1e-5", ["spin must be +1", "'1'"]),
    ("1", '"1e-5"', ["c_f must be a number", "'1e-5'"]),
    ("1", "true", ["c_f must be a number", "True"]),
    ("1", "-1e-5", ["c_f must be > 0"]),
])
def test_thruster_fields_are_taken_as_written_or_refused(tmp_path, spin, c_f, words):
    """A value TOML gives as another type is refused, never converted (no int(1.5) == 1)."""
    from qm_pin.model.thrusters import layout_from_toml

    path = tmp_path / "t.toml"
    path.write_text(THRUSTER.format(spin=spin, c_f=c_f))
    with pytest.raises(ParameterError) as info:
        layout_from_toml(path)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    path.write_text(THRUSTER.format(spin="-1", c_f="1e-5").replace("[0.2, 0.0, 0.0]",
                                                                   '["0.2", 0, 0]'))
    with pytest.raises(ParameterError, match="position and axis must be 3 finite numbers, "
                                             "got position = \\['0.2', 0, 0\\]"):
        layout_from_toml(path)
    path.write_text(THRUSTER.format(spin="-1", c_f="1e-5"))
    (t,) = layout_from_toml(path).thrusters
    assert t.spin == -1 and t.position_B == (0.2, 0.0, 0.0) and t.c_f == 1e-5


def _foreign_files(folder) -> dict:
    """Files that are not an .npz of named arrays (each must be one clean refusal)."""
    import pickle

    files = {"array.npy": None, "pickle.pkl": pickle.dumps({"t": [0, 1]}),
             "text.npz": b"t,q\n0,1\n", "empty.npz": b""}
    for name, data in files.items():
        if data is None:
            np.save(folder / name, np.zeros(3))
        else:
            (folder / name).write_bytes(data)
    np.savez(folder / "objects.npz", t=np.array([{"a": 1}, None], dtype=object))
    (folder / "folder.npz").mkdir()
    return sorted(p for p in folder.iterdir())


def test_view_and_mpc_refuse_files_that_are_not_npz_archives(tmp_path):
    for path in _foreign_files(tmp_path):
        assert_clean_refusal(["view", str(path), "--html", str(tmp_path / "x.html")],
                             str(path))
        assert_clean_refusal(["mpc", "--trajectory", str(path), "--out",
                              str(tmp_path / "o")], str(path))
    assert not (tmp_path / "x.html").exists() and not (tmp_path / "o").exists()


def test_a_trajectory_with_text_arrays_is_refused(tmp_path):
    path = tmp_path / "trajectory.npz"
    np.savez(path, t=np.array(["0", "1"]), q=np.zeros((2, 9)), v=np.zeros((2, 8)),
             thrust=np.zeros((1, 4)), joint_torque=np.zeros((1, 2)),
             ee_position=np.zeros((2, 3)))
    assert_clean_refusal(["mpc", "--trajectory", str(path), "--out", str(tmp_path / "o")],
                         "array 't' is not numeric")


@pytest.mark.parametrize("data", [b"\xff\xfe\x00binary", b"scenario = 3\n",
                                  b"factors = 'm'\n"])
def test_study_files_of_the_wrong_kind_are_one_line(tmp_path, data):
    path = tmp_path / "s.toml"
    path.write_bytes(data)
    assert_clean_refusal(["study", "robustness", "--file", str(path), "--out",
                          str(tmp_path / "o")], str(path))
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "study.json").write_bytes(data)  # an index that is not a study's
    assert_clean_refusal(["study", "robustness", "--out", str(tmp_path / "o"), "--resume"],
                         "study.json")
