"""``gesture-agent calibrate`` and ``teach`` end to end on a randomised virtual cell."""

import numpy as np
import pytest
import yaml

from agent.cli import main
from agent.config import load_config
from agent.recording import RecordingWriter
from agent.records import DepthFrame, SourceItem

META = {"source": "test", "worker_id": "nobody", "seed": 0}


@pytest.fixture(scope="module")
def scene(random_cells, tmp_path_factory):
    """A cell unlike the bundled config (its camera, bench and claws moved), as a YAML file."""
    path = tmp_path_factory.mktemp("scene") / "scene.yaml"
    path.write_text(yaml.safe_dump(random_cells[3].to_dict(), sort_keys=False))
    return path


@pytest.fixture(scope="module")
def calibrated(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "cal.yaml"
    code = main(["calibrate", "--scene", str(scene), "--frames", "5", "--out", str(out)])
    assert code == 0
    return out


def _to_teach(path):
    return [line.split()[3] for line in path.read_text().splitlines() if line.startswith("# to teach: ")]


def _fixture(cfg, name):
    return np.array(
        {
            "right_claw": cfg.robot.right_claw_m,
            "left_claw": cfg.robot.left_claw_m,
            "box": cfg.box.centre_m,
            "gun_rest": cfg.gun_rest_m,
        }[name]
    )


def test_calibrate_recovers_the_scene_and_lists_what_to_teach(scene, calibrated, cfg):
    truth, got = load_config(scene), load_config(calibrated)
    assert abs(got.camera.position_m[2] - truth.camera.position_m[2]) < 0.01
    for k in ("tilt_deg", "roll_deg", "yaw_deg"):
        assert abs(getattr(got.camera, k) - getattr(truth.camera, k)) < 0.5, k
    assert abs(got.bench.top_height_m - truth.bench.top_height_m) < 0.01
    assert calibrated.read_text().startswith("# written by gesture-agent calibrate from the virtual cell")
    to_teach = _to_teach(calibrated)
    assert "gun_rest" in to_teach  # never visible in the empty cell
    for name in ("right_claw", "left_claw", "box", "gun_rest"):
        if name in to_teach:  # the prior's place, until taught
            assert np.array_equal(_fixture(got, name), _fixture(cfg, name)), name
        else:
            assert np.linalg.norm(_fixture(got, name) - _fixture(truth, name)) < 0.015, name


def test_calibrate_prints_a_residual_per_quantity(scene, tmp_path, capsys):
    assert main(["calibrate", "--scene", str(scene), "--frames", "3", "--out", str(tmp_path / "c.yaml")]) == 0
    out = capsys.readouterr().out
    for what in ("camera height", "camera tilt", "camera yaw", "bench top", "RMS", "right_claw located"):
        assert what in out, what
    assert "gun_rest: not located" in out and "gesture-agent teach gun_rest" in out


def test_calibrate_never_overwrites_without_force_and_never_in_place(scene, calibrated, tmp_path, capsys):
    before = calibrated.read_text()
    assert main(["calibrate", "--scene", str(scene), "--frames", "3", "--out", str(calibrated)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists" in err[0] and "--force" in err[0]
    assert calibrated.read_text() == before
    assert main(["calibrate", "--config", str(calibrated), "--out", str(calibrated), "--force"]) == 1
    assert "is the config read" in capsys.readouterr().err
    copy = tmp_path / "copy.yaml"
    copy.write_text("old")
    assert main(["calibrate", "--scene", str(scene), "--frames", "5", "--out", str(copy), "--force"]) == 0
    assert load_config(copy).camera == load_config(calibrated).camera


def test_calibrate_refuses_an_ambiguous_recording_with_one_line(cfg, tmp_path, capsys):
    rec = tmp_path / "covered.garec"
    with RecordingWriter(rec, cfg.camera, META) as w:
        for k in range(4):  # the lens covered: nothing in range
            w.add(SourceItem(DepthFrame(k, k / 15.0, np.zeros((240, 320), np.uint16))))
    out = tmp_path / "never.yaml"
    assert main(["calibrate", "--recording", str(rec), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and err[0].startswith("gesture-agent: calibration failed: ") and "valid depth" in err[0]
    )
    assert not out.exists()


def test_calibrate_runs_on_the_recordings_own_camera(random_cells, tmp_path, capsys):
    from agent.sim.cells import EmptyCell

    truth = random_cells[1]
    cell = EmptyCell(truth, seed=5, resolution=(640, 480))
    rec = tmp_path / "empty640.garec"
    with RecordingWriter(rec, cell.camera_config, META) as w:
        for k in range(3):
            w.add(SourceItem(DepthFrame(k, k / 15.0, cell.empty_frame(k))))
    out = tmp_path / "c640.yaml"
    assert main(["calibrate", "--recording", str(rec), "--out", str(out)]) == 0, capsys.readouterr().err
    got = load_config(out)
    assert (got.camera.width, got.camera.height, got.camera.fx) == (640, 480, cell.camera_config.fx)
    assert abs(got.camera.position_m[2] - truth.camera.position_m[2]) < 0.01


def test_teaching_what_calibrate_listed_completes_the_config(scene, calibrated, tmp_path, capsys):
    truth, config = load_config(scene), calibrated
    to_teach = _to_teach(calibrated)
    # this cell's box and left claw lie beyond the image border: calibrate could not see them,
    # nor can teach
    assert {"box", "left_claw", "gun_rest"} <= set(to_teach)
    for name, why in (("box", "hold it in view"), ("left_claw", "outside the camera's view")):
        out = tmp_path / f"{name}.yaml"
        assert main(["teach", name, "--config", str(config), "--scene", str(scene), "--out", str(out)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and why in err[0] and not out.exists(), err
        to_teach.remove(name)
    for name in to_teach:
        out = tmp_path / f"taught-{name}.yaml"
        argv = ["teach", name, "--config", str(config), "--scene", str(scene), "--out", str(out)]
        assert main(argv) == 0, capsys.readouterr().err
        printed = capsys.readouterr().out
        assert "hold your" in printed and f"{name} taught at" in printed and "spread" in printed
        assert out.read_text().startswith(f"# written by gesture-agent teach {name}")
        before, after = load_config(config), load_config(out)
        assert after.camera == before.camera and after.bench == before.bench
        config = out
    final = load_config(config)
    for name in ("right_claw", "gun_rest"):
        err = _fixture(final, name) - _fixture(truth, name)
        # a taught point is the perceived hand's place: within a few cm of the true one in the
        # plane; the box and the gun rest lie on the bench top
        assert np.linalg.norm(err[:2]) < (0.03 if name in to_teach else 0.015), name
        if name in ("box", "gun_rest"):
            assert _fixture(final, name)[2] == pytest.approx(final.bench.top_height_m)


def test_teach_refuses_what_it_cannot_use(scene, calibrated, tmp_path, capsys):
    out = tmp_path / "t.yaml"
    assert main(["teach", "box", "--scene", str(scene), "--out", str(out)]) == 1
    assert "--config: give the calibrated config" in capsys.readouterr().err
    assert main(["teach", "box", "--config", str(calibrated), "--out", str(out), "--seconds", "0"]) == 1
    assert "--seconds: must be within" in capsys.readouterr().err
    assert main(["teach", "box", "--config", str(calibrated), "--out", str(calibrated)]) == 1
    assert "is the config read" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["teach", "robot_arm", "--config", str(calibrated), "--out", str(out)])
    assert exc.value.code == 2
    assert not out.exists()


def test_teach_refuses_a_recording_of_another_camera(cfg, calibrated, tmp_path, capsys):
    rec = tmp_path / "other.garec"
    cam = cfg.camera.at_resolution(640, 480)
    with RecordingWriter(rec, cam, META) as w:
        w.add(SourceItem(DepthFrame(0, 0.0, np.zeros((480, 640), np.uint16))))
    out = tmp_path / "t.yaml"
    assert (
        main(["teach", "box", "--config", str(calibrated), "--recording", str(rec), "--out", str(out)]) == 1
    )
    err = capsys.readouterr().err
    assert "calibrate on this camera first" in err and len(err.strip().splitlines()) == 1


def test_a_claw_in_view_is_taught_near_its_take_point(scene, calibrated, tmp_path, capsys):
    out = tmp_path / "right.yaml"
    argv = ["teach", "right_claw", "--config", str(calibrated), "--scene", str(scene), "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    assert "hold your right hand under the right claw" in capsys.readouterr().out
    err = _fixture(load_config(out), "right_claw") - _fixture(load_config(scene), "right_claw")
    assert np.linalg.norm(err) < 0.03


def test_calibrate_refuses_a_camera_that_does_not_see_the_workers_head(cfg, tmp_path, capsys):
    from agent.sim.cells import moved_camera

    away = moved_camera(cfg, shift_m=(0.0, 0.02, -0.46), tilt_deg=9.5, roll_deg=5.0, yaw_deg=-12.0)
    scene = tmp_path / "away.yaml"
    scene.write_text(yaml.safe_dump(away.to_dict(), sort_keys=False))
    out = tmp_path / "never.yaml"
    assert main(["calibrate", "--scene", str(scene), "--frames", "3", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not see a 1.50 m worker's head" in err[0], err
    assert not out.exists()
