"""Viewer without a browser: results loader, subsampling, HTML export, loopback server, CLI."""

from __future__ import annotations

import base64
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from qm_pin import cli
from qm_pin.model import kinematics
from qm_pin.infra.errors import QmPinError
from qm_pin.model.params import TABLE_II
from qm_pin.model.robot import load_robot
from qm_pin.viewer import (
    configuration,
    export_html,
    load_motion,
    select_frames,
)
from qm_pin.viewer.results import ResultsError
from qm_pin.viewer.scene import THRUST_SCALE, rotor_positions
from qm_pin.viewer.server import start_server


def synthetic(duration: float = 2.0, rate: float = 100.0, seed: int = 0) -> dict:
    """A short motion: body rising and yawing, arm swinging (t in s, q Pinocchio)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    q = np.zeros((len(t), 9))
    q[:, 0] = 0.1 * t
    q[:, 2] = 0.5 + 0.1 * t
    yaw = 0.3 * t
    q[:, 5], q[:, 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    q[:, 7] = 0.8 * np.sin(np.pi * t / duration)
    q[:, 8] = 0.6 * t / duration
    w = 220.0 + rng.uniform(-20, 20, (len(t), 4))
    return {"t": t, "q": q, "rotor_speed": w, "targets": np.array([[0.2, 0.0, 0.3]])}


def save(tmp_path: Path, name: str = "r.npz", **arrays) -> Path:
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


# ------------------------------------------------------------------ loader refusals
def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ResultsError, match="not found"):
        load_motion(tmp_path / "nope.npz")


def test_foreign_file_is_refused(tmp_path):
    path = tmp_path / "r.npz"
    path.write_text("not a zip")
    with pytest.raises(ResultsError, match="not a readable NumPy .npz"):
        load_motion(path)


@pytest.mark.parametrize("missing", ["t", "q"])
def test_npz_without_t_or_q_is_refused(tmp_path, missing):
    arrays = synthetic()
    del arrays[missing]
    with pytest.raises(ResultsError, match=f"no array '{missing}'"):
        load_motion(save(tmp_path, **arrays))


@pytest.mark.parametrize("key, value, pattern", [
    ("q", np.zeros((5, 9)), r"'q' must have shape \(201, 9\)"),
    ("t", np.zeros((201, 2)), r"'t' must have shape \(K,\)"),
    ("ee_position", np.zeros((201, 2)), r"'ee_position'.*shape \(201, 3\)"),
    ("ee_desired", np.zeros((200, 3)), r"'ee_desired'.*shape \(201, 3\)"),
    ("rotor_speed", np.zeros((201, 3)), r"'rotor_speed'.*shape \(201, 4\)"),
    ("thrust", np.zeros((199, 4)), r"'thrust'.*\(201, 4\) or \(200, 4\)"),
    ("targets", np.zeros((2, 2)), r"'targets' must have shape \(M, 3\)"),
])
def test_wrong_shapes_are_refused(tmp_path, key, value, pattern):
    arrays = synthetic()
    arrays[key] = value
    with pytest.raises(ResultsError, match=pattern):
        load_motion(save(tmp_path, **arrays))


@pytest.mark.parametrize("key", ["q", "t", "rotor_speed"])
def test_nan_rows_are_refused_with_their_row(tmp_path, key):
    rng = np.random.default_rng(7)
    arrays = synthetic()
    row = int(rng.integers(10, 190))
    arrays[key] = arrays[key].copy()
    arrays[key][row] = np.nan
    with pytest.raises(ResultsError, match=f"'{key}' has NaN.*row {row}"):
        load_motion(save(tmp_path, **arrays))


def test_time_must_increase(tmp_path):
    arrays = synthetic()
    arrays["t"] = arrays["t"].copy()
    arrays["t"][50] = arrays["t"][49]
    with pytest.raises(ResultsError, match="strictly increasing.*row 50"):
        load_motion(save(tmp_path, **arrays))


def test_zero_quaternion_is_refused():
    arrays = synthetic()
    arrays["q"][3, 3:7] = 0.0
    with pytest.raises(ResultsError, match="row 3 has a zero quaternion"):
        load_motion(arrays)


def test_cli_prints_one_line_and_exits_2(tmp_path, capsys):
    path = save(tmp_path, t=np.arange(3.0))
    assert cli.main(["view", str(path), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("qm-pin: error: ") and "'q'" in err[0]
    assert not (tmp_path / "x.html").exists()


# ------------------------------------------------------------------ loader results
def test_thrust_from_rotor_speed_and_held_last_row():
    arrays = synthetic()
    motion = load_motion(arrays)
    np.testing.assert_allclose(motion.thrust, TABLE_II.b * arrays["rotor_speed"] ** 2)
    f = np.random.default_rng(3).uniform(0, 3, (len(arrays["t"]) - 1, 4))
    motion = load_motion({"t": arrays["t"], "q": arrays["q"], "thrust": f})
    assert motion.thrust.shape == (len(arrays["t"]), 4)
    np.testing.assert_array_equal(motion.thrust[-1], f[-1])
    np.testing.assert_array_equal(motion.thrust[:-1], f)


def test_ee_path_computed_matches_paper_kinematics():
    arrays = synthetic()
    del arrays["rotor_speed"]
    motion = load_motion(arrays)
    for i in (0, 77, len(arrays["t"]) - 1):
        _, p = kinematics.ee_pose_I_from_q(TABLE_II, arrays["q"][i])
        np.testing.assert_allclose(motion.ee_position[i], np.asarray(p).ravel(), atol=1e-12)
    assert motion.thrust is None


def test_given_ee_position_is_kept():
    arrays = synthetic()
    arrays["ee_position"] = np.random.default_rng(1).normal(size=(len(arrays["t"]), 3))
    np.testing.assert_array_equal(load_motion(arrays).ee_position, arrays["ee_position"])


# ------------------------------------------------------------------ subsampling
def test_subsampling_of_a_long_run():
    t = np.linspace(0.0, 10.0, 10001)  # 10 s at 1 kHz
    idx = select_frames(t, fps=30)
    assert idx[0] == 0 and idx[-1] == 10000
    assert 300 <= len(idx) <= 302
    gaps = np.diff(t[idx])
    assert gaps[:-1].min() >= 1 / 30 - 1e-3 and gaps.max() <= 1 / 30 + 1e-3
    assert 150 <= len(select_frames(t, fps=30, speed=2.0)) <= 152
    assert 600 <= len(select_frames(t, fps=60)) <= 602


def test_coarse_motion_keeps_every_row():
    t = np.linspace(0.0, 5.0, 21)  # an optimiser's 21 nodes
    np.testing.assert_array_equal(select_frames(t, fps=30), np.arange(21))


def test_bad_speed_is_refused():
    with pytest.raises(ResultsError, match="speed"):
        select_frames(np.linspace(0, 1, 5), fps=30, speed=0.0)


# ------------------------------------------------------------------ HTML export
def decoded_commands(html: str) -> list[dict]:
    blobs = re.findall(r'"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    path = tmp_path_factory.mktemp("html") / "motion.html"
    arrays = synthetic()
    arrays["ee_desired"] = load_motion(arrays).ee_position + 0.01
    export_html(arrays, path, speed=1.0)
    return path, arrays


def test_export_is_self_contained(exported):
    html = exported[0].read_text()
    assert re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", html) is None
    assert "<script src" not in html and "<link" not in html
    assert "viewer.connect" not in html  # no websocket to a server
    assert "MeshCat.Viewer" in html and len(html) > 500_000  # the viewer script is inlined


def test_export_has_robot_paths_markers_and_animation(exported):
    cmds = decoded_commands(exported[0].read_text())
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for node in ("pinocchio/visuals/base_0", "pinocchio/visuals/link1_0",
                 "pinocchio/visuals/link2_0", "qm_pin/ee_path", "qm_pin/ee_desired",
                 "qm_pin/targets/0", "qm_pin/ground", "qm_pin/inertial_frame",
                 "qm_pin/rotors/rotor1/shaft"):
        assert f"/meshcat/{node}" in objects, node
    assert cmds[-1]["type"] == "set_animation"  # replayed after the objects it moves


def test_animation_keyframes_follow_pinocchio(exported):
    _, arrays = exported
    anim = decoded_commands(exported[0].read_text())[-1]["animations"]
    clips = {a["path"]: a["clip"] for a in anim}
    clip = clips["/meshcat/pinocchio/visuals/link2_0"]
    pos = next(tr for tr in clip["tracks"] if tr["name"] == ".position")["keys"]
    idx = select_frames(arrays["t"], clip["fps"])
    assert len(pos) == len(idx)
    robot = load_robot(TABLE_II, with_visuals=True)
    data, gdata = robot.data(), pin.GeometryData(robot.visual_model)
    gid = robot.visual_model.getGeometryId("link2_0")
    for k in (0, len(idx) // 2, len(idx) - 1):
        i = idx[k]
        assert pos[k]["time"] == pytest.approx(arrays["t"][i] * clip["fps"])
        pin.forwardKinematics(robot.model, data, arrays["q"][i])
        pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
        np.testing.assert_allclose(pos[k]["value"], gdata.oMg[gid].translation, atol=1e-9)


def test_thrust_arrows_scale_with_thrust(exported):
    _, arrays = exported
    anim = decoded_commands(exported[0].read_text())[-1]["animations"]
    clip = {a["path"]: a["clip"] for a in anim}["/meshcat/qm_pin/rotors/rotor3/shaft"]
    keys = next(tr for tr in clip["tracks"] if tr["name"] == ".scale")["keys"]
    idx = select_frames(arrays["t"], clip["fps"])
    expect = THRUST_SCALE * TABLE_II.b * arrays["rotor_speed"][idx, 2] ** 2
    np.testing.assert_allclose([k["value"][2] for k in keys], expect, rtol=1e-6)


def test_speed_compresses_playback_time(tmp_path):
    arrays = synthetic()
    path = export_html(arrays, tmp_path / "fast.html", speed=2.0)
    anim = decoded_commands(path.read_text())[-1]["animations"][0]["clip"]
    last = max(k["time"] for tr in anim["tracks"] for k in tr["keys"]) / anim["fps"]
    assert last == pytest.approx(arrays["t"][-1] / 2.0)


def test_rotor_positions_follow_the_conventions():
    d = TABLE_II.d
    np.testing.assert_array_equal(rotor_positions(), [[d, 0, 0], [0, -d, 0], [-d, 0, 0],
                                                      [0, d, 0]])


def test_configuration_attitude_in_radians():
    q = configuration(0.1, 0.2, roll=0.3, pitch=-0.2, yaw=1.0)
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    np.testing.assert_allclose(R, np.asarray(kinematics.R_IB_from_euler(0.3, -0.2, 1.0)),
                               atol=1e-12)
    np.testing.assert_array_equal(q[7:], [0.1, 0.2])


def test_cli_configuration_html_uses_degrees(tmp_path):
    path = tmp_path / "c.html"
    assert cli.main(["view", "--html", str(path), "--th1", "90", "--yaw", "180"]) == 0
    cmds = decoded_commands(path.read_text())
    rotors = next(c for c in cmds if c["type"] == "set_transform"
                  and c["path"] == "/meshcat/qm_pin/rotors")
    M = np.array(rotors["matrix"]).reshape(4, 4).T  # column-major
    np.testing.assert_allclose(M[:3, 0], [-1, 0, 0], atol=1e-9)  # yaw 180 deg: x_B = -X


# ------------------------------------------------------------------ live server
def listening_addresses(port: int) -> set[str]:
    """IPv4 addresses with a socket LISTENing on ``port`` (from /proc/net/tcp)."""
    out = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if state == "0A" and int(p, 16) == port:
            out.add(".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def test_server_listens_on_loopback_by_default():
    with start_server() as server:
        assert server.web_url.startswith("http://127.0.0.1:")
        assert server.zmq_url.startswith("tcp://127.0.0.1:")
        assert listening_addresses(server.port) == {"127.0.0.1"}
    assert server.process.poll() is not None
    assert listening_addresses(server.port) == set()


def test_explicit_host_is_honoured():
    """Control for the test above: the check sees an all-interfaces socket when asked."""
    with start_server(host="0.0.0.0") as server:
        assert listening_addresses(server.port) == {"0.0.0.0"}


def test_cli_default_host_is_loopback():
    args = cli.build_parser().parse_args(["view"])
    assert args.host is None  # _serve then uses 127.0.0.1


def test_cli_live_stops_cleanly_on_ctrl_c(tmp_path):
    path = save(tmp_path, **synthetic())
    proc = subprocess.Popen([sys.executable, "-m", "qm_pin.cli", "view", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("viewer at http://127.0.0.1:"), line
        port = int(line.split(":")[2].split("/")[0])
        assert listening_addresses(port) == {"127.0.0.1"}
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "viewer stopped" in out
    deadline = time.monotonic() + 5
    while listening_addresses(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert listening_addresses(port) == set()  # the server process is gone


def test_server_dies_with_its_parent(tmp_path):
    code = ("import time; from qm_pin.viewer.server import start_server; "
            "s = start_server(); print(s.port, s.process.pid, flush=True); time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        port, pid = map(int, parent.stdout.readline().split())
        assert listening_addresses(port) == {"127.0.0.1"}
        parent.kill()  # no atexit, no signal handler: the child must notice by itself
        parent.wait()
        deadline = time.monotonic() + 5
        while Path(f"/proc/{pid}").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        gone = not Path(f"/proc/{pid}").exists() or "Z" in _state(pid)
        if not gone:
            os.kill(pid, signal.SIGKILL)
        assert gone
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return "Z"


def test_user_errors_are_qmpinerrors():
    assert issubclass(ResultsError, QmPinError)


def test_frames_option_draws_and_animates_triads(tmp_path):
    path = export_html(synthetic(), tmp_path / "frames.html", frames=True)
    cmds = decoded_commands(path.read_text())
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for name in ("base", "joint1", "joint2", "ee"):
        assert f"/meshcat/pinocchio/frames/{name}" in objects
    clips = {a["path"] for a in cmds[-1]["animations"]}
    assert "/meshcat/pinocchio/frames/ee" in clips


def test_long_run_stays_small(tmp_path):
    t = np.linspace(0.0, 10.0, 10001)  # 10 s at 1 kHz
    q = np.zeros((len(t), 9))
    q[:, 6], q[:, 7] = 1.0, np.sin(t)
    small = export_html({"t": t[:301], "q": q[:301]}, tmp_path / "a.html").stat().st_size
    big = export_html({"t": t, "q": q}, tmp_path / "b.html").stat().st_size
    assert big < small + 2_000_000  # 301 keyframes, not 10001


def test_cli_warns_when_not_on_loopback(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "qm_pin.cli", "view", "--host", "0.0.0.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        warning = proc.stderr.readline()
        line = proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "warning" in warning and "0.0.0.0" in warning
    assert line.startswith("viewer at http://127.0.0.1:")  # a URL the browser can open
    assert proc.returncode == 0
