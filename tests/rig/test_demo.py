"""``rig demo`` end to end on a small scenario, checked against its ground truth."""

import json
import time

import cv2
import numpy as np
import pytest

from rig.cli import main
from rig.demo import run_demo
from rig.errors import DemoConfigError, StageError
from rig.viz.readback import first_screen, read_recording
from rig.viz.recording import PIXEL_OFFSET
from rig.viz.viewer import rerun_executable, verify_rrd
from tests.conftest import small_demo_config


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo")
    cfg = small_demo_config(tmp, frames=14, visits=8, count=3)
    out = tmp / "out"
    report = run_demo(out, config=cfg, progress=False, log=lambda *a: None)
    return out, report


def test_every_output_is_written(demo):
    out, _ = demo
    for name in ("rig.yaml", "rig.json", "camera_info/left.yaml", "camera_info/right.yaml",
                 "registration.json", "can.asc", "demo.rrd", "report.json",
                 "sequences/ground_truth.json", "targets/left.png", "registration/left/0000.png"):
        assert (out / name).is_file(), name
    assert len(list((out / "sequences" / "left").glob("*.png"))) == 14
    fs = cv2.FileStorage(str(out / "rig.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("M1").mat().shape == (3, 3) and fs.getNode("D1").mat().shape == (1, 5)


def test_report_against_ground_truth(demo):
    out, report = demo
    assert json.loads((out / "report.json").read_text())["seed"] == report["seed"]
    st = report["stereo"]
    assert abs(st["baseline_error_pct"]) < 0.1
    assert st["rotation_error_deg"] < 0.1
    for side in ("left", "right"):
        for name in ("fx", "fy", "cx", "cy"):
            p = report["cameras"][side][name]
            assert abs(p["error"]) < 4 * p["sigma"] + 0.05, (side, name, p)
    g = report["guidance"]
    assert g["targets_reached"] == g["targets_total"] == 3
    # the mission's goal (issue 11): the tool tip within 0.5 mm of every true target
    assert g["max_tool_tip_error_mm"] < 0.5
    for m in g["moves"]:
        assert m["arrival_error"] < 1e-4  # confirmed from the drives' feedback
    assert report["registration"]["T_base_cam_translation_error_mm"] < 5.0
    assert report["timings_s"]["total"] > 0  # the duration itself: tests/bench/bench_demo.py


def test_the_report_states_one_noise_figure_and_the_units(demo):
    """One corner noise, measured (pooled from the target sheets' residuals) and said; the
    targets' 1σ propagated from it, in the base frame: a part of the tool tip's predicted 1σ
    (which adds the registration and the arm), not 10× it; a unit on every length."""
    from rig.demo.report import report_text
    from rig.mission.accuracy import pixel_sigma_from_residuals

    out, report = demo
    noise = report["noise"]["pixel_sigma_px"]
    assert 0 < noise < 0.3 and "pooled" in report["noise"]["source"]
    for k, t in report["triangulation"].items():
        base = np.linalg.norm(t["sigma_base_mm"])
        assert base == pytest.approx(np.linalg.norm(t["sigma_mm"]), rel=1e-9)  # a rotation
        tip = report["tool_tip_sigma_mm"][k]
        assert tip["pixel_sigma_open"] == pytest.approx(noise, rel=1e-12)
        assert 0.2 * tip["open_loop"]["norm"] < base <= tip["open_loop"]["norm"]
    text = report_text(report)
    assert f"corner noise {noise:.4f} px, pooled from" in text
    assert "µm" not in text and "1σ along base x, y, z" in text and " arrival " in text
    assert all(line.count(" mm") >= 1 for line in text.splitlines()
               if line.startswith(("target ", "stereo", "registration")))
    assert pixel_sigma_from_residuals([1.0], [4]) == pytest.approx(np.sqrt(2))


def _tool_path_deviations_mm(out, moves) -> list[float]:
    """Per move after the first: how far (mm) the tool tip left the straight segment from
    the previous target's reached point to this one's, from its first move to its last
    correction.  The tool path is the FK of the joints the drives reported, decoded from
    the CAN log."""
    from guidance import Puma560
    from guidance.canlog import read_log

    q = read_log(out / "can.asc")["q_reported"]
    t = np.arange(1, len(q) + 1) * 0.01  # bus time of each SYNC (cycle_time of the config)
    T_flange_tool = np.eye(4)
    T_flange_tool[2, 3] = 0.10  # robot.tool of configs/demo.toml
    P = Puma560(tool=T_flange_tool).fk_batch(q)[:, :3, 3]
    devs = []
    for a, b in zip(moves[:-1], moves[1:], strict=True):
        pa, pb = np.asarray(a["reached_base"]), np.asarray(b["reached_base"])
        on = (t > b["t_start"] + 1e-6) & (t <= b["t_end"] + 1e-6)
        assert on.sum() > 10
        u = (pb - pa) / np.linalg.norm(pb - pa)
        X = P[on] - pa
        s = np.clip(X @ u, 0.0, np.linalg.norm(pb - pa))
        devs.append(1000 * float(np.linalg.norm(X - s[:, None] * u, axis=1).max()))
    return devs


def test_tool_path_between_neighbouring_targets_is_the_straight_segment(demo):
    # issue 11 asks for 5 cm; the moves are straight tool lines
    # (guidance.trajectory.plan_move), which keep it within 1 mm (joint-space quintics
    # between the same targets leave the segment by 13-33 mm).
    out, report = demo
    moves = report["guidance"]["moves"]
    assert len(moves) >= 2
    assert all(b["path"] == "line" for b in moves[1:])
    devs = _tool_path_deviations_mm(out, moves)
    assert max(devs) < 1.0, devs
    np.testing.assert_allclose([m["path_deviation_mm"] for m in moves[1:]], devs, atol=0.01)


def test_closed_loop_is_reported_and_recorded(demo):
    """Per target: the open-loop error next to the final one, the corrections the loop made
    from what the rig saw, and the predicted 1σ at the tool tip; the views are on disk and in
    the recording."""
    out, report = demo
    moves = report["guidance"]["moves"]
    for m in moves:
        assert np.isfinite(m["open_loop_error_mm"]) and m["loop_status"] != "off"
        assert 0 <= m["corrections"] <= 3 and len(m["gaps_mm"]) >= 1
        sig = report["tool_tip_sigma_mm"][m["target"]]
        assert sig["open_loop"]["norm"] > 0 and len(sig["open_loop"]["xyz"]) == 3
        assert sig["closed_loop"]["norm"] > 0
        assert (out / "closed_loop" / "left" / f"{m['target']}_0.png").is_file()
    assert sum(m["corrections"] for m in moves) >= 1
    # the loop moves the right way: the gaps it measures shrink as it corrects
    first = np.median([m["gaps_mm"][0] for m in moves if len(m["gaps_mm"]) > 1])
    last = np.median([m["gaps_mm"][-1] for m in moves if len(m["gaps_mm"]) > 1])
    assert last < 0.5 * first
    saved = json.loads((out / "report.json").read_text())
    assert set(saved["tool_tip_sigma_mm"]) == {str(m["target"]) for m in moves}
    rec = read_recording(out / "demo.rrd")
    for entity in ("/closed_loop/tool_tip", "/closed_loop/target", "/closed_loop/gap",
                   "/plots/guidance/gap_mm"):
        assert entity in rec, entity


def test_recording_holds_the_pipeline_numbers(demo):
    out, report = demo
    rec = read_recording(out / "demo.rrd")
    rig = json.loads((out / "rig.json").read_text())
    # rerun stores Mat3x3 column-major, in float32
    K = np.asarray(rec["/rig/left"]["Pinhole:image_from_camera"].latest[0]).reshape(3, 3).T
    left = rig["left"]
    np.testing.assert_allclose(
        K, [[left["fx"], left.get("skew", 0.0), left["cx"] + PIXEL_OFFSET],
            [0, left["fy"], left["cy"] + PIXEL_OFFSET], [0, 0, 1]], rtol=1e-6)
    tri = np.asarray(rec["/targets/triangulated"]["Points3D:positions"].latest).reshape(-1, 3)
    goals = np.array([m["goal_base"] for m in report["guidance"]["moves"]])
    np.testing.assert_allclose(np.sort(tri, axis=0), np.sort(goals, axis=0), atol=1e-6)
    for entity in ("/robot/joint_transforms/joint1", "/robot/tool_path/reported",
                   "/registration/marker/triangulated", "/targets/uncertainty",
                   "/plots/per_view_rms/left", "/plots/joints/reported_rad", "/log/demo",
                   "/rig/right/image/residuals", "/board"):
        assert entity in rec, entity
    if rerun_executable() is None:
        pytest.skip("the rerun CLI is not in this rerun-sdk wheel")
    verify_rrd(out / "demo.rrd")
    # the file carries its viewer layout (a blueprint store beside the recording)
    import subprocess

    printed = subprocess.run([rerun_executable(), "rrd", "print", str(out / "demo.rrd")],
                             capture_output=True, text=True, timeout=120).stdout
    assert "ViewportBlueprint" in printed and "/rig/left" in printed


def test_the_recording_opens_on_a_useful_first_screen(demo):
    """Opened with a plain `rerun demo.rrd`: the camera images with their corners, the
    calibration plots and the log on the timeline the viewer opens on, few labels in 3-D,
    nothing 2-D outside a camera (the 3-D view's error badge)."""
    out, report = demo
    fs = first_screen(out / "demo.rrd")
    assert fs.timeline == "frame"
    for cam in ("left", "right"):
        for entity in (f"/rig/{cam}/image", f"/rig/{cam}/image/detected"):
            assert entity in fs.shown[f"{cam} camera"], entity
    assert fs.shown["per-view RMS (px)"] == ["/plots/per_view_rms/left",
                                             "/plots/per_view_rms/right"]
    assert sorted(fs.labels_3d) == sorted(f"T{m['target']}" for m in report["guidance"]["moves"])
    assert fs.unprojected_2d == []
    assert fs.log_entries >= 3  # detection and stereo summaries, the demo's report
    # on sim_time the camera views hold what the rig saw: every visit, then the targets,
    # then each look of the closed loop
    rec = read_recording(out / "demo.rrd")
    t_images = rec["/rig/left/image"]["Image:buffer"].times["sim_time"]
    n_frames = len(list((out / "sequences" / "left").glob("*.png")))
    n_visits = len(list((out / "registration" / "left").glob("*.png")))
    n_looks = len(list((out / "closed_loop" / "left").glob("*.png")))
    assert n_looks >= 1
    # the last calibration image at sim_time 0 (the views were empty before the first visit)
    assert np.sum(np.isfinite(t_images)) == 1 + n_visits + 1 + n_looks
    assert np.sum(np.isnan(t_images)) == n_frames
    assert np.all(np.diff(t_images[np.isfinite(t_images)]) > 0)
    assert np.nanmin(t_images) == 0.0
    for cam in ("left", "right"):
        rows = rec[f"/rig/{cam}/image"]["Image:buffer"]
        ts = rows.times["sim_time"]
        at_zero = [np.asarray(rows[i][0], np.uint8) for i in range(len(ts)) if ts[i] == 0.0]
        last_frame = [np.asarray(rows[i][0], np.uint8) for i in range(len(ts))
                      if np.isnan(ts[i])][-1]
        assert len(at_zero) == 1 and np.array_equal(at_zero[0], last_frame), cam
    # left and right plotted in their own colours, the joints named as the arm names them
    colors = [rec[f"/plots/per_view_rms/{cam}"]["SeriesLines:colors"][-1][0]
              for cam in ("left", "right")]
    assert colors[0] != colors[1]
    from guidance import Puma560

    joints = list(Puma560().joint_names)
    assert list(rec["/plots/joints/reported_rad"]["SeriesLines:names"][-1]) == joints
    assert list(rec["/plots/joints_commanded/commanded_rad"]["SeriesLines:names"][-1]) == [
        f"{j} commanded" for j in joints]


def test_accuracy_map_of_the_demo_output(demo, tmp_path, capsys):
    """``rig accuracy`` on the demo's rig.yaml and registration.json: a map whose open-loop
    1σ at the targets' height is of the size the demo predicted for its targets."""
    out, report = demo
    assert main(["accuracy", "--rig", str(out / "rig.yaml"), "--registration",
                 str(out / "registration.json"), "--out", str(tmp_path / "map.npz"),
                 "--spacing", "0.1", "--z", "0.45", "--facing", "rig"]) == 0
    m = np.load(tmp_path / "map.npz")
    assert m["mask"].sum() > 20 and (tmp_path / "map.png").is_file()
    pred = [mv["tool_tip_sigma_mm"]["open_loop"]["norm"] for mv in report["guidance"]["moves"]]
    assert np.nanmin(m["sigma_open_mm"]) < 1.5 * max(pred)
    assert np.nanmax(m["sigma_open_mm"]) > 0.5 * min(pred)


def test_existing_output_is_not_clobbered(demo, capsys):
    out, _ = demo
    before = (out / "rig.yaml").read_bytes()
    assert main(["demo", "--out", str(out), "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "rig.yaml").read_bytes() == before


def test_a_target_region_no_camera_pair_sees_is_refused_at_once(tmp_path, monkeypatch):
    """A right camera whose principal point is 10,000 px off its image sees none of the region:
    refused before the random placement spends its 10,000 tries (5 s of CPU to say so)."""
    import rig.targets.sheets as sheets
    from guidance.paths import configs_dir
    from rig.demo import load_config
    from rig.synth.scenario import build_scenario

    tries = []
    sheet_pixels = sheets.sheet_pixels
    monkeypatch.setattr(sheets, "sheet_pixels", lambda *a: tries.append(1) or sheet_pixels(*a))
    text = (configs_dir() / "demo.toml").read_text()
    assert text.count("cx = 390.0") == 1
    cfg = tmp_path / "demo.toml"
    cfg.write_text(text.replace("cx = 390.0", "cx = 10760.0"))
    with pytest.raises(DemoConfigError, match="no point of the target region"):
        build_scenario(load_config(cfg), np.random.default_rng(0))
    assert tries == []
    cfg.write_text(text)  # the shipped region is seen: the same code places every target
    assert len(build_scenario(load_config(cfg), np.random.default_rng(0)).T_base_targets) >= 1


def test_bad_config_value_names_the_key(tmp_path):
    cfg = small_demo_config(tmp_path, frames='"many"')
    with pytest.raises(DemoConfigError, match="'calibration.frames' = 'many' is invalid"):
        run_demo(tmp_path / "o", config=cfg, progress=False, log=lambda *a: None)
    broken = tmp_path / "broken.toml"
    broken.write_text(cfg.read_text().replace("[rig]", "[rig\n"))
    assert main(["demo", "--config", str(broken), "--out", str(tmp_path / "p")]) == 2


def _unseen_registration_config(tmp_path, **changes):
    """The small demo with the registration's visits drawn in a box behind the rig: the
    scenario and the calibration run, the registration stage fails (no visit is seen)."""
    cfg = small_demo_config(tmp_path, **changes)
    text = cfg.read_text()
    box = "region_min = [0.25, -0.35, 0.45]\nregion_max = [0.65, 0.30, 0.85]"
    assert text.count(box) == 1
    cfg.write_text(text.replace(box, "region_min = [2.5, -1.2, 1.4]\n"
                                     "region_max = [2.6, -1.1, 1.5]"))
    return cfg


def test_failing_stage_is_named_and_earlier_files_stay(tmp_path):
    cfg = _unseen_registration_config(tmp_path, frames=6, visits=6)
    with pytest.raises(StageError) as e:
        run_demo(tmp_path / "o", config=cfg, progress=False, log=lambda *a: None)
    assert e.value.stage == "registration" and "registration.region_min/max" in str(e.value)
    assert (tmp_path / "o" / "rig.yaml").is_file()  # the calibration stage's output
    assert (tmp_path / "o" / "demo.rrd").is_file()


def test_bad_config_is_refused_before_anything_is_written(tmp_path):
    """Every key is checked when the scenario is read: one the registration stage uses
    (it needs ≥ 6 visits) fails the run before the minutes of rendering and calibration."""
    cfg = small_demo_config(tmp_path, frames=6, visits=2)
    with pytest.raises(DemoConfigError, match="'registration.visits' = 2 must be ≥ 6"):
        run_demo(tmp_path / "o", config=cfg, progress=False, log=lambda *a: None)
    assert not (tmp_path / "o").exists()


def test_ctrl_c_stops_the_arm_and_closes_the_recording(tmp_path, monkeypatch):
    from guidance.commander import DriveCommander
    from rig.viz.readback import has_footer

    calls = {"moves": 0, "stops": 0}  # stops after the interrupt (every move stops first)
    move, stop = DriveCommander.stream, DriveCommander.stop  # every move streams its path

    def move_then_interrupt(self, traj, **kw):
        calls["moves"] += 1
        if calls["moves"] == 3:
            raise KeyboardInterrupt
        return move(self, traj, **kw)

    def counting_stop(self, *a, **kw):
        calls["stops"] += calls["moves"] >= 3
        return stop(self, *a, **kw)

    monkeypatch.setattr(DriveCommander, "stream", move_then_interrupt)
    monkeypatch.setattr(DriveCommander, "stop", counting_stop)
    cfg = small_demo_config(tmp_path, frames=6)
    out = tmp_path / "o"
    assert main(["demo", "--config", str(cfg), "--out", str(out), "--quiet"]) == 130
    assert calls["moves"] == 3 and calls["stops"] >= 1
    assert has_footer(out / "demo.rrd")
    assert (out / "rig.yaml").is_file()



def _numbers(report: dict) -> dict:
    """The report without what legitimately differs between two runs of one scenario."""
    return {k: v for k, v in report.items() if k not in ("timings_s", "out_dir")}


def _user_files(out):
    return {out / "sequences" / "my_notes.txt": b"lens cap off at 10:02",
            out / "targets" / "mine.png": b"\x89PNG not the demo's",
            out / "notes.md": b"# my run"}


def test_force_removes_only_what_the_demo_wrote(tmp_path):
    """``--force`` removes the files its manifest lists, also after a failed run, and
    nothing else; the same ``--seed`` renders and calibrates the same, another seed not.
    (The scenario fails at registration, no visit seen, to keep this quick.)"""
    from rig.demo.output import MANIFEST

    cfg = _unseen_registration_config(tmp_path, frames=6, visits=6)
    out, other = tmp_path / "o", tmp_path / "other"
    args = ["demo", "--config", str(cfg), "--out", str(out), "--quiet", "--seed", "11"]
    assert main(args) == 2  # the registration stage fails; its manifest is written
    first = json.loads((out / "rig.json").read_text())
    mine = _user_files(out)
    for path, data in mine.items():
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(data)
    stale = out / "registration" / "left" / "0099.png"  # as if from a run with more visits
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_bytes(b"x")
    manifest = json.loads((out / MANIFEST).read_text())
    assert "sequences/left/0005.png" in manifest["files"] and "rig.yaml" in manifest["files"]
    manifest["files"].append("registration/left/0099.png")
    (out / MANIFEST).write_text(json.dumps(manifest))

    assert main([*args, "--force"]) == 2
    for path, data in mine.items():
        assert path.read_bytes() == data, path
    assert not stale.exists() and not (out / "registration" / "left").exists()
    listed = set(json.loads((out / MANIFEST).read_text())["files"])
    assert not listed & {p.relative_to(out).as_posix() for p in mine}
    second = json.loads((out / "rig.json").read_text())
    assert second["left"] == first["left"] and second["right"] == first["right"]
    assert main([*args[:4], str(other), "--quiet"]) == 2  # the config's own seed, 7
    assert json.loads((other / "rig.json").read_text())["left"] != first["left"]


@pytest.mark.slow
def test_force_and_seed_on_complete_runs(tmp_path):
    """Two complete runs with ``--seed 11``, the second with ``--force`` over the first: the
    user's files survive, the report numbers repeat, the true targets are seed 11's."""
    from rig.demo import load_config
    from rig.synth.scenario import build_scenario

    cfg = small_demo_config(tmp_path, frames=6, visits=6, count=2)
    out = tmp_path / "o"
    args = ["demo", "--config", str(cfg), "--out", str(out), "--quiet", "--seed", "11"]
    assert main(args) == 0
    first = json.loads((out / "report.json").read_text())
    mine = _user_files(out)
    for path, data in mine.items():
        path.write_bytes(data)
    assert main([*args, "--force"]) == 0
    for path, data in mine.items():
        assert path.read_bytes() == data, path
    second = json.loads((out / "report.json").read_text())
    assert first["seed"] == second["seed"] == 11
    assert _numbers(second) == _numbers(first)
    truth = {s: build_scenario(load_config(cfg), np.random.default_rng(s)).T_base_targets
             for s in (11, 7)}  # 7: the config's own seed
    moves = second["guidance"]["moves"]
    for m in moves:
        np.testing.assert_allclose(m["true_base"], truth[11][m["target"]][:3, 3], atol=1e-12)
    assert min(np.linalg.norm(np.array(m["true_base"]) - truth[7][m["target"]][:3, 3])
               for m in moves) > 1e-3


def test_two_seeds_give_different_scenes():
    from rig.demo import load_config
    from rig.synth.scenario import build_scenario

    spec = load_config()
    a, b, a2 = (build_scenario(spec, np.random.default_rng(s)) for s in (3, 4, 3))
    pa = np.array([T[:3, 3] for T in a.T_base_targets.values()])
    pb = np.array([T[:3, 3] for T in b.T_base_targets.values()])
    assert np.min(np.linalg.norm(pa[:, None] - pb[None], axis=2)) > 1e-3
    np.testing.assert_array_equal(pa, [T[:3, 3] for T in a2.T_base_targets.values()])


def test_force_removes_nothing_it_cannot_trust(tmp_path, capsys):
    """A folder the demo did not write (no manifest), or a manifest naming a file outside
    the folder, makes ``--force`` refuse with one line; every file stays."""
    from rig.demo.output import MANIFEST

    out = tmp_path / "o"
    (out / "sequences" / "left").mkdir(parents=True)
    theirs = out / "sequences" / "left" / "0000.png"
    theirs.write_bytes(b"a user's own frame")
    args = ["demo", "--out", str(out), "--force", "--quiet"]
    assert main(args) == 2
    assert MANIFEST in capsys.readouterr().err
    outside = tmp_path / "precious.txt"
    outside.write_text("keep")
    (out / MANIFEST).write_text(json.dumps({"files": ["sequences/left/0000.png",
                                                      "../precious.txt"]}))
    assert main(args) == 2
    assert "../precious.txt" in capsys.readouterr().err
    assert theirs.read_bytes() == b"a user's own frame" and outside.read_text() == "keep"


@pytest.mark.slow
def test_default_demo_reaches_every_target_within_half_a_millimetre(tmp_path):
    """Issue 11's goal on the shipped scenario (configs/demo.toml, its own seed): every
    target within 0.5 mm of the truth, the open-loop error and the predicted 1σ next to
    it. The truth is the scenario rebuilt from the seed; the tool tip is the FK of the
    joints the drives reported at the end of each move, decoded from the CAN log, and the
    report's own error (the joints as they settled) must agree with it."""
    from guidance import Puma560
    from guidance.canlog import read_log
    from rig.demo import load_config
    from rig.synth.scenario import build_scenario

    out = tmp_path / "out"
    report = run_demo(out, progress=False, log=lambda *a: None)
    spec = load_config()
    scen = build_scenario(spec, np.random.default_rng(spec.seed))
    g = report["guidance"]
    assert g["targets_reached"] == g["targets_total"] == len(scen.T_base_targets)
    q = read_log(out / "can.asc")["q_reported"]
    t = np.arange(1, len(q) + 1) * spec.robot.cycle_time
    P = Puma560(tool=scen.T_flange_tool).fk_batch(q)[:, :3, 3]
    for m in g["moves"]:
        truth = scen.T_base_targets[m["target"]][:3, 3]
        at_end = P[np.searchsorted(t, m["t_end"] + 1e-6) - 1]
        assert 1000 * np.linalg.norm(at_end - truth) < 0.5, m
        assert m["tool_tip_error_mm"] < 0.5, m
        assert abs(m["tool_tip_error_mm"] - 1000 * np.linalg.norm(at_end - truth)) < 0.1
        assert np.isfinite(m["open_loop_error_mm"])
        assert report["tool_tip_sigma_mm"][m["target"]]["open_loop"]["norm"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_closed_loop_on_other_seeds(tmp_path, seed):
    """The small demo on other seeds: every target reached within the mission's 0.5 mm,
    and wherever the loop corrected, the gap it measures has shrunk (its own convergence)
    or the loop saw that it had not and stopped."""
    cfg = small_demo_config(tmp_path, frames=14, visits=8, count=3)
    report = run_demo(tmp_path / "out", config=cfg, progress=False, log=lambda *a: None,
                      seed=seed)
    g = report["guidance"]
    assert g["targets_reached"] == g["targets_total"] == 3
    assert g["max_tool_tip_error_mm"] < 0.5
    corrected = [m for m in g["moves"] if m["corrections"] > 0]
    for m in corrected:
        # the gap it measures shrinks, or the loop stopped at the first look where it did
        # not (a look biased by more than the gap: rig.mission.loop.close_the_loop)
        assert (m["gaps_mm"][-1] < m["gaps_mm"][0]
                or "did not shrink" in m["loop_status"]), m


def test_a_visit_whose_path_is_refused_is_drawn_again():
    """The registration's visits are vetted by the path check from the previous visit: a
    refused path (seeds 9 and 22 of the small demo: link 2 in the pedestal's keep-out, which
    failed the run when the arm got there) makes the planner draw another visit."""
    from guidance import Puma560, SafeWorkspace, UnsafePath
    from rig.demo import load_config
    from rig.demo.registration import plan_visits
    from rig.synth.scenario import build_scenario

    spec = load_config()
    arm = Puma560(safe_workspace=SafeWorkspace(z_min=0.05))
    calls = []

    def plan(q_goal, q_start):
        calls.append((np.array(q_goal), np.array(q_start)))
        if len(calls) == 1:
            raise UnsafePath("refused for the test")

    runs = []
    for vet in (None, plan):
        rng = np.random.default_rng(5)
        scen = build_scenario(spec, rng)
        runs.append(np.array(plan_visits(spec.registration, arm, scen, rng, arm.qn, plan=vet)))
    free, vetted = runs
    n = spec.registration.visits
    assert len(vetted) == len(free) == n == len(calls) - 1
    assert np.allclose(calls[0][0], free[0])  # the refused visit is the unvetted first one
    assert not np.any(np.all(np.isclose(vetted, free[0]), axis=1))  # ... and is not kept
    starts = np.vstack([arm.qn, vetted[:-1]])  # each kept visit vetted from the previous
    assert np.allclose([c[0] for c in calls[1:]], vetted)
    assert np.allclose([c[1] for c in calls[1:]], starts)


def test_the_drives_hold_still_while_the_demo_plans(tmp_path, monkeypatch):
    """Enabled drives fault (EMCY 0x8700 SYNC_LOST) when SYNC stops for ``sync_timeout``
    (1 s); planning a move (IK, the path, its collision check) takes that long on a loaded
    machine: the 14 registration visits took 1.4-2.2 s at load 4 on 2 cores, and ``rig
    demo --seed 40`` / ``57`` failed so at t = 0.050 s, the first visit.  Every plan must
    run while the drives hold still (quick stop: not watched), as ``guidance.guide`` plans
    before it enables.  Here the planner is slower than the watchdog (a loaded machine) and
    the simulated drives' own states are read at every plan."""
    from functools import partialmethod

    from guidance import commander, route, sim
    from guidance.cia402 import DriveState
    from rig.demo import load_config
    from rig.demo.arm import connect_arm, release_arm
    from rig.demo.guidance import guide_to_targets
    from rig.demo.registration import register_with_marker
    from rig.synth.scenario import build_scenario

    timeout = 0.4
    monkeypatch.setattr(sim.SimulatedPuma560, "__init__", partialmethod(
        sim.SimulatedPuma560.__init__, sync_timeout=timeout))
    sims, enabled_at_plan = [], []
    start, plan = sim.SimulatedPuma560.start, commander.DriveCommander.plan
    route_plan = route.plan_move

    def kept_start(self):
        sims.append(self)
        return start(self)

    def slow_plan(self, *a, **kw):
        enabled_at_plan.append(sum(d.state == DriveState.OPERATION_ENABLED
                                   for d in sims[-1].drives))
        time.sleep(1.25 * timeout)
        return plan(self, *a, **kw)

    routes = [0]

    def slow_route_plan(*a, **kw):  # the route's planning (guidance.route), as slow
        routes[0] += 1
        enabled_at_plan.append(sum(d.state == DriveState.OPERATION_ENABLED
                                   for d in sims[-1].drives))
        time.sleep(1.25 * timeout)
        return route_plan(*a, **kw)

    monkeypatch.setattr(sim.SimulatedPuma560, "start", kept_start)
    monkeypatch.setattr(commander.DriveCommander, "plan", slow_plan)
    monkeypatch.setattr(route, "plan_move", slow_route_plan)

    class NoRecording:
        def log_text(self, *a, **kw):
            pass

    spec = load_config(small_demo_config(tmp_path, visits=6, count=2))
    rng = np.random.default_rng(5)
    scen = build_scenario(spec, rng)
    arm = connect_arm(spec.robot, tmp_path, rng)
    try:
        reg = register_with_marker(spec, tmp_path, scen, scen.rig, arm, rng, NoRecording())
        goals = {k: T[:3, 3] for k, T in scen.T_base_targets.items()}
        guided = guide_to_targets(spec.robot, arm, scen, goals)
    finally:
        release_arm(arm)
    assert reg.result.n_visits == 6 and not arm.cmd.emcy_log
    # the commander's: each visit's path, planned once as it is vetted, the first target,
    # home; the route's: the second target's (one or more weighed)
    assert len(enabled_at_plan) - routes[0] == 6 + 1 + 1 and routes[0] >= 1
    assert not any(enabled_at_plan), enabled_at_plan
    for m in guided.moves:  # the true targets as goals: only the arm's repeatability is left
        assert m.arrival_error < 1e-4 and m.tool_tip_error_mm < 0.1


@pytest.mark.slow
def test_paths_between_targets_stay_straight_where_a_facing_pose_needs_another_branch(
        tmp_path):
    """Seed 8 of a small demo: the pose facing the rig at target 11 that the closed loop
    tried second, and every one at target 12, were on the shoulder's other branch, whose
    joint-space quintic swung the tool tip 1.16 m off the segment between the targets
    (seeds 57, 63, 88, 123, 256 of the default demo: 41-1338 mm).  The poses a straight
    tool line reaches come first, a retry only by such a line, and a target no facing
    pose is a line away from is reached open loop along one: issue 11's 5 cm, with every
    target within its 0.5 mm."""
    cfg = small_demo_config(tmp_path, frames=6, visits=6, count=3)
    out = tmp_path / "out"
    report = run_demo(out, config=cfg, progress=False, log=lambda *a: None, seed=8)
    g = report["guidance"]
    assert g["targets_reached"] == g["targets_total"] == 3
    devs = _tool_path_deviations_mm(out, g["moves"])
    assert max(devs) < 50.0, devs
    assert abs(g["max_path_deviation_mm"] - max(devs)) < 0.01
    assert g["max_tool_tip_error_mm"] < 0.5


def test_open_loop_move_turns_the_tool_where_the_kept_orientation_cannot_go_straight():
    """Where seed 777 of the default demo left the arm at target 11 (elbow 20 mrad from its
    limit, the tool facing the rig), a straight line to target 12 with the tool's
    orientation kept, or the IK's, runs the elbow into its limit or the wrist through its
    singularity: their quintics leave the segment by 84 and 88 mm, the best-facing pose's
    by 71 mm.  Turned about its tip first, the tool moves along the segment; the planned
    tool tip (FK of every sample of the legs) is checked against the segment."""

    from guidance import DriveCommander, Puma560, SafeWorkspace
    from guidance.route import PATH_TOLERANCE, open_loop_option, path_option

    T_flange_tool = np.eye(4)
    T_flange_tool[2, 3] = 0.10
    robot = Puma560(tool=T_flange_tool, safe_workspace=SafeWorkspace(z_min=0.05))
    q0 = np.array([1.146508, 0.589557, -3.907458, 0.605842, 1.018742, 4.592136])
    p = np.array([0.38573453389177126, -0.2391879520681237, 0.3298873311670424])
    cmd = DriveCommander(robot, {"interface": "virtual", "channel": "unused"})  # never opened
    kept = robot.fk(q0)
    kept[:3, 3] = p
    assert path_option(robot, q0, kept, 0.01)[2] > 50.0  # the kept orientation: a quintic
    plans, dev = open_loop_option(robot, q0, p, 0.01, cmd.check)
    assert dev <= 1000 * PATH_TOLERANCE and [m.trajectory.kind for m in plans] == ["line",
                                                                                 "line"]
    # the plans are moved as they are (DriveCommander.move_to_goal with plan=): each from
    # where the one before ends; the planned tool tip against the segment
    np.testing.assert_array_equal(plans[0].q_start, q0)
    np.testing.assert_allclose(plans[1].q_start, plans[0].trajectory.q[-1], atol=1e-12)
    a, q = robot.fk(q0)[:3, 3], plans[-1].trajectory.q[-1]
    P = np.vstack([robot.fk_batch(m.trajectory.q)[:, :3, 3] for m in plans])
    u = (p - a) / np.linalg.norm(p - a)
    s = np.clip((P - a) @ u, 0.0, np.linalg.norm(p - a))
    assert np.linalg.norm(P - a - s[:, None] * u, axis=1).max() < 1e-3
    np.testing.assert_allclose(robot.fk(q)[:3, 3], p, atol=1e-6)


def test_each_goal_of_the_demo_is_solved_once_and_its_path_checked_once(tmp_path,
                                                                         monkeypatch):
    """As ``rig guide``'s trip (tests/guidance/test_guidance_can.py), the demo's
    registration and guidance stages, closed loop on: per visit and per target, the goal
    of every move is solved by IK once (``Puma560.ik`` from the joints the move starts at)
    and its path checked once (``check_path``), however many poses and routes were weighed
    before it (each weighed goal solved once from a given start, each weighed path checked
    at most once); every path streamed was checked exactly once."""
    from collections import Counter

    from guidance import DriveCommander, Puma560, commander
    from rig.demo import load_config
    from rig.demo.arm import connect_arm, release_arm
    from rig.demo.camera import closed_loop_setup
    from rig.demo.guidance import guide_to_targets
    from rig.demo.registration import register_with_marker
    from rig.demo.targets import locate_targets
    from rig.synth.scenario import build_scenario

    class NoRecording:
        def log_text(self, *a, **kw):
            pass

    spec = load_config(small_demo_config(tmp_path, visits=6, count=3))
    rng = np.random.default_rng(spec.seed)
    scen = build_scenario(spec, rng)
    arm = connect_arm(spec.robot, tmp_path, rng)
    try:
        solved, checked, streamed, reports = Counter(), Counter(), [], []
        ik, check = Puma560.ik, commander.check_path
        stream, move = DriveCommander.stream, DriveCommander.move_to_goal

        def key(goal, q):
            return np.asarray(goal, float).tobytes(), np.asarray(q, float).tobytes()

        def counted_ik(self, goal, q_current=None, **kw):
            solved[key(goal, q_current)] += 1
            return ik(self, goal, q_current, **kw)

        def counted_check(robot, traj, *a, **kw):
            checked[np.asarray(traj.q).tobytes()] += 1
            return check(robot, traj, *a, **kw)

        def kept_stream(self, traj, **kw):
            streamed.append(np.asarray(traj.q).tobytes())
            return stream(self, traj, **kw)

        def kept_move(self, *a, **kw):
            reports.append(move(self, *a, **kw))
            return reports[-1]

        monkeypatch.setattr(Puma560, "ik", counted_ik)
        monkeypatch.setattr(commander, "check_path", counted_check)
        monkeypatch.setattr(DriveCommander, "stream", kept_stream)
        monkeypatch.setattr(DriveCommander, "move_to_goal", kept_move)
        reg = register_with_marker(spec, tmp_path, scen, scen.rig, arm, rng, NoRecording())
        seen = locate_targets(spec.targets.image_noise, tmp_path, scen, scen.rig,
                              reg.result.T_base_cam, rng, NoRecording())
        loop, scene = closed_loop_setup(spec.closed_loop, spec.targets.image_noise, scen,
                                        scen.rig, reg.result, seen, rng)
        guided = guide_to_targets(spec.robot, arm, scen, seen.base, loop, scene)
    finally:
        release_arm(arm)
    assert [m.target for m in guided.moves] == list(seen.base) and len(seen.base) == 3
    assert sum(m.corrections for m in guided.moves) >= 1  # the loop moved too
    assert max(solved.values()) == 1, [n for n in solved.values() if n > 1]
    assert max(checked.values()) == 1, [n for n in checked.values() if n > 1]
    # the registration's visits (each path checked as it was vetted), every move to a
    # target and the way home
    assert len(streamed) == 6 + len(reports) + 1
    assert all(checked[q] == 1 for q in streamed)
    for target in seen.base:
        mine = [r for r in reports if r.target == f"target {target}"
                or r.target.startswith(f"target {target}, ")]
        assert mine, target
        for r in mine:
            assert solved[key(r.goal, r.q_start)] == 1, r.target
            assert checked[np.asarray(r.trajectory.q).tobytes()] == 1, r.target
            assert r.arrival_error < spec.robot.arrival_tolerance
