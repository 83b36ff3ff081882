"""The command line's options: one meaning per name across commands, every default shown in
``--help``, the renamed spellings as deprecated aliases, ``--version``, ``--params`` wherever
a model is built, ``qm-pin urdf`` on stdout, the default output folders ignored by git.

The table of every option of every command is read from the parsers themselves
(:func:`option_table`), so a new option is checked the day it is added.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from qm_pin import cli
from qm_pin.commands import options as O
from qm_pin.model.params import TABLE_II

REPO = Path(__file__).resolve().parents[1]


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def option_table(commands: dict[str, argparse.ArgumentParser]):
    """{option string: [(command, action), ...]} of every shown option of every command."""
    table: dict[str, list] = {}
    for name, parser in commands.items():
        for action in parser._actions:
            if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
                continue
            for flag in action.option_strings:
                table.setdefault(flag, []).append((name, action))
    return table


def meaning(action: argparse.Action) -> tuple:
    """What an option means: its registry entry (or its own help), destination, value type
    and arity."""
    opt = getattr(action, "option", None)
    return (opt.meaning if opt else action.help, action.dest,
            getattr(action.type, "__name__", action.type), action.nargs, type(action).__name__)


def conflicts(commands: dict[str, argparse.ArgumentParser]) -> list[str]:
    """One line per option name that two commands use with two meanings, or without the
    registry's definition."""
    out = []
    for flag, uses in sorted(option_table(commands).items()):
        if len({c for c, _ in uses}) < 2:
            continue
        for command, action in uses:
            opt = getattr(action, "option", None)
            if opt is None or flag not in opt.spellings or O.OPTIONS.get(opt.name) is not opt:
                out.append(f"{flag} of {command}: not defined by qm_pin.commands.options")
        if len({meaning(a) for _, a in uses}) > 1:
            out.append(f"{flag}: " + "; ".join(f"{c}: {meaning(a)}" for c, a in uses))
    return out


@pytest.fixture(scope="module")
def commands():
    return subparsers(cli.build_parser())


def test_every_command_is_read(commands):
    assert set(commands) == set(cli.COMMANDS)


def test_one_meaning_per_option_name(commands):
    assert conflicts(commands) == []


def test_the_checker_sees_a_name_with_two_meanings():
    """The checker itself: --horizon as a final time in one command and a prediction horizon
    in another (ad hoc, outside the registry) is found twice over."""
    parser = cli.OneLineParser(prog="x")
    sub = parser.add_subparsers()
    a, b = sub.add_parser("a"), sub.add_parser("b")
    a.add_argument("--horizon", type=float, help="final time, s")
    b.add_argument("--horizon", type=float, help="prediction horizon, s")
    found = conflicts(subparsers(parser))
    assert len(found) == 3 and "final time" in found[-1] and "prediction" in found[-1]
    c, d = sub.add_parser("c"), sub.add_parser("d")
    O.add(c, "--horizon")
    O.add(d, "--horizon", detail="another clause", default=2.0)
    assert conflicts({"c": c, "d": d}) == []


def test_the_registry_holds_shared_options_only(commands):
    """An option of one command belongs in that command's module."""
    table = option_table(commands)
    for name in O.OPTIONS:
        users = {c for c, _ in table.get(name, ())}
        assert len(users) >= 2, f"{name} is used by {sorted(users)} only"


def test_every_option_shows_its_default(commands):
    missing = []
    for name, parser in commands.items():
        assert "(default: " in parser.format_help()
        for action in parser._actions:
            if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
                continue
            if not action.option_strings and action.required:
                continue  # a required positional argument (study KIND) has no default
            text = O.help_text(parser, action)
            if "(default: " not in text or "(default: None)" in text:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}: "
                               f"{text}")
    assert missing == []


def test_help_prints_the_defaults():
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        cli.main(["mpc", "--help"])
    assert exc.value.code == 0
    text = " ".join(out.getvalue().split())
    assert "--prediction-horizon S prediction horizon, s (default: 0.5)" in text
    assert "--saturation, --no-saturation" in text and "(default: on)" in text
    assert "--horizon" not in text.replace("--prediction-horizon", "")  # the alias is hidden


def run(argv):
    """(exit status, stdout, stderr) of ``qm-pin argv``, in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("command,old,new", [(c, o, n) for c, names in O.RENAMED.items()
                                             for o, n in names.items()])
def test_renamed_options_work_for_one_release_with_one_warning(command, old, new):
    parser = cli.build_parser(command)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        by_old = parser.parse_args([command, old, "4"])
    assert vars(by_old) == vars(parser.parse_args([command, new, "4"]))
    assert vars(by_old) != vars(parser.parse_args([command]))
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and old in lines[0] and "deprecated" in lines[0] and new in lines[0]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        parser.parse_args([command, new, "4"])
    assert err.getvalue() == ""


def test_mpc_horizon_knots_and_final_time(monkeypatch, tmp_path):
    """The renamed options reach the MPC's configuration; MpcConfig's one-line errors name
    them as qm-pin mpc spells them."""
    import ocp.mpc

    seen = {}

    def fake_run_mpc(reference, problem=None, config=None, plant_error=None, noise=None):
        seen.update(problem=problem, config=config, plant_error=plant_error)
        raise KeyboardInterrupt  # stop here: the CLI reports an interruption

    monkeypatch.setattr(ocp.mpc, "run_mpc", fake_run_mpc)
    rc, _, _ = run(["mpc", "--target", "0", "0", "-0.2", "--prediction-horizon", "0.4",
                    "--prediction-knots", "20", "--t-final", "1.5", "--no-saturation",
                    "--out", str(tmp_path)])
    cfg, err = seen["config"], seen["plant_error"]
    assert (cfg.horizon, cfg.knots, cfg.duration, err.saturation) == (0.4, 20, 1.5, False)
    rc, _, stderr = run(["mpc", "--prediction-knots", "1", "--out", str(tmp_path)])
    assert rc == 2 and stderr.count("\n") == 1
    assert "--prediction-knots must be >= 2" in stderr


def test_mpc_params_is_the_controllers_model_and_the_plants(monkeypatch, tmp_path):
    import ocp.mpc

    seen = {}

    def fake_run_mpc(reference, problem=None, config=None, plant_error=None, noise=None):
        seen.update(problem=problem, plant_error=plant_error)
        raise KeyboardInterrupt

    monkeypatch.setattr(ocp.mpc, "run_mpc", fake_run_mpc)
    light = TABLE_II.replace(m=0.45)
    light.to_toml(tmp_path / "light.toml")
    run(["mpc", "--target", "0", "0", "-0.2", "--params", str(tmp_path / "light.toml"),
         "--out", str(tmp_path / "o")])
    assert seen["problem"].vehicle.params == light
    assert seen["plant_error"].params(seen["problem"].vehicle.params) == light
    (tmp_path / "bad.toml").write_text("m = nan\n")
    rc, _, stderr = run(["mpc", "--params", str(tmp_path / "bad.toml"), "--out",
                         str(tmp_path / "o")])
    assert rc == 2 and stderr.count("\n") == 1 and "'m' must be finite" in stderr


def test_study_params_and_numbers(tmp_path):
    """study: --params goes into the study's scenario (its id); numbers parsed with the
    finite checks of the other commands, refused in one line before any run."""
    from qm_pin.commands.study import definition

    light = TABLE_II.replace(m=0.45)
    light.to_toml(tmp_path / "light.toml")
    parser = cli.build_parser("study")
    args = parser.parse_args(["study", "robustness", "--params", str(tmp_path / "light.toml")])
    assert definition(args).scenario["params"] == light.as_dict()
    plain = definition(parser.parse_args(["study", "robustness"]))
    assert "params" not in plain.scenario and plain.study_id != definition(args).study_id
    for argv, words in ((["--t-final", "nan"], "--t-final"), (["--runs", "0"], "--runs"),
                        (["--dt", "inf"], "--dt"), (["--workers", "1.5"], "--workers"),
                        (["--seed", "x"], "--seed")):
        rc, _, stderr = run(["study", "robustness", *argv])
        assert rc == 2 and stderr.count("\n") == 1 and words in stderr, (argv, stderr)
    (tmp_path / "bad.toml").write_text("m = -1\n")
    rc, _, stderr = run(["study", "robustness", "--params", str(tmp_path / "bad.toml"),
                         "--out", str(tmp_path / "o")])
    assert rc == 2 and stderr.count("\n") == 1 and "'m' must be > 0" in stderr
    assert not (tmp_path / "o").exists()


def test_study_params_set_the_nominal_model_of_each_row():
    from qm_pin.studies.runner import base_config, plant_values, reach_problem

    light = TABLE_II.replace(m=0.45)
    scenario = {"params": light.as_dict()}
    assert base_config(scenario).params == light
    assert plant_values({"m": 0.1}, light)["m"] == pytest.approx(0.45 * 1.1)
    assert reach_problem(scenario, (0.5, 0.0, 0.3)).vehicle.params == light


def test_version_is_the_package_metadata():
    from importlib.metadata import version

    rc, out, _ = run(["--version"])
    assert rc == 0 and out.strip() == f"qm-pin {version('qm-pin')}"
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert version("qm-pin") == pyproject["project"]["version"]


def test_urdf_goes_to_stdout_or_out_never_over_the_committed_file(tmp_path, monkeypatch):
    from qm_pin.model.urdf import URDF_PATH, generate_urdf

    monkeypatch.chdir(tmp_path)
    before = URDF_PATH.stat().st_mtime_ns
    light = TABLE_II.replace(m=0.45)
    light.to_toml(tmp_path / "light.toml")
    rc, out, _ = run(["urdf", "--params", str(tmp_path / "light.toml")])
    assert rc == 0 and out == generate_urdf(light) and list(tmp_path.iterdir()) == [
        tmp_path / "light.toml"]
    rc, out, _ = run(["urdf", "--out", str(tmp_path / "x.urdf")])
    assert rc == 0 and (tmp_path / "x.urdf").read_text() == generate_urdf(TABLE_II)
    assert URDF_PATH.stat().st_mtime_ns == before


def test_default_output_folders_are_ignored_by_git(commands):
    ignored = {line.strip().rstrip("/") for line in (REPO / ".gitignore").read_text().split()}
    folders = set()
    for name, parser in commands.items():
        for action in parser._actions:
            if "--out" in action.option_strings and name != "urdf":
                default = action.default or O.help_text(parser, action).split("(default: ")[1]
                folders.add(str(default).split("/")[0].rstrip(")"))
    assert folders == {"sim_out", "optimize_out", "mpc_out", "study_out"}
    assert folders <= ignored


def test_cli_max_iter_default_is_ocps():
    from ocp.solvers import DEFAULT_MAX_ITER
    from qm_pin.commands import optimize

    assert optimize.DEFAULT_MAX_ITER == DEFAULT_MAX_ITER


def test_version_and_help_need_no_heavy_import():
    """`qm-pin --version` answers without importing casadi or pinocchio."""
    code = ("import sys; from qm_pin.cli import main\n"
            "try:\n    main(['--version'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('casadi', 'pinocchio') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, timeout=120)
    assert res.stdout.strip().splitlines()[-1] == "[]", res.stdout + res.stderr
