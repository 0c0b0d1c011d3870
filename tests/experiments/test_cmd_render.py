"""``wmrlab render`` through the real CLI entry point."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from wmrlab.experiments.cli.main import main
from wmrlab.vision.camera import default_camera
from wmrlab.vision.camera_file import camera_from_toml, camera_to_toml
from wmrlab.vision.markers import MarkerSpec


def test_render_writes_frame_truth_and_camera(tmp_path, capsys):
    out = tmp_path / "frame1"
    rc = main(
        [
            "render",
            "--pose",
            "0.5,-0.2,1.0",
            "--speed",
            "0.4",
            "--omega",
            "0.2",
            "--seed",
            "3",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    assert "frame.png" in capsys.readouterr().out
    image = cv2.imread(str(out / "frame.png"), cv2.IMREAD_UNCHANGED)
    assert image.shape == (480, 720) and image.dtype == np.uint8
    truth = json.loads((out / "truth.json").read_text())
    assert {"t", "robots"} <= set(truth)
    (robot,) = truth["robots"]
    assert {"id", "x", "y", "theta", "marker", "corners_px"} <= set(robot)
    assert set(robot["marker"]) >= {"dictionary", "id", "size", "height"}
    assert robot["marker"]["dictionary"] == "DICT_4X4_50"
    assert (robot["x"], robot["y"], robot["theta"]) == (0.5, -0.2, 1.0)
    cam = camera_from_toml((out / "camera.toml").read_text())
    assert cam == default_camera()
    marker = MarkerSpec(**{k: robot["marker"][k] for k in ("dictionary", "id", "size", "height")})
    expected = cam.project(marker.corners_in_field(np.array([0.5, -0.2, 1.0])))
    assert np.allclose(np.array(robot["corners_px"]), expected, atol=1e-9)


@pytest.mark.slow
def test_render_same_seed_same_png_and_options(tmp_path):
    args = ["render", "default", "--pose=-0.6,0.4,90", "--degrees", "--speed", "0.3", "--out"]
    assert main([*args, str(tmp_path / "a"), "--seed", "7"]) == 0
    assert main([*args, str(tmp_path / "b"), "--seed", "7"]) == 0
    assert main([*args, str(tmp_path / "c"), "--seed", "8"]) == 0
    a, b, c = ((tmp_path / d / "frame.png").read_bytes() for d in "abc")
    assert a == b and a != c
    truth = json.loads((tmp_path / "a" / "truth.json").read_text())
    assert truth["robots"][0]["theta"] == pytest.approx(np.pi / 2)
    # Another camera file and colour output.
    cam_file = tmp_path / "cam.toml"
    cam_file.write_text(camera_to_toml(default_camera(1280, 960)))
    assert (
        main(
            [
                "render",
                "--pose",
                "0,0,0",
                "--camera",
                str(cam_file),
                "--bgr",
                "--out",
                str(tmp_path / "d"),
            ]
        )
        == 0
    )
    image = cv2.imread(str(tmp_path / "d" / "frame.png"), cv2.IMREAD_UNCHANGED)
    assert image.shape == (960, 1280, 3)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--pose", "0.5,0.2"], "--pose '0.5,0.2': expected X,Y,THETA"),
        (["--pose", "a,b,c"], "--pose 'a,b,c'"),
        (["--pose", "2.0,0,0"], "robot 0 at (2.0, 0.0) m is outside the field"),
        (["--pose", "0,0,0", "--width", "721", "--height", "480"], "width = 721 px is odd"),
        (["--pose", "0,0,0", "--marker-dict", "DICT_X"], "unknown marker dictionary 'DICT_X'"),
        (["--pose", "0,0,0", "--exposure", "0.1"], "exposure = 0.1 s is longer"),
        (["nonsense", "--pose", "0,0,0"], "unknown scenario 'nonsense'"),
    ],
)
def test_bad_input_one_line_exit_2_and_nothing_written(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    rc = main(["render", *argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err
    assert err.count("\n") == 1 and err.startswith("wmrlab render: error:")
    assert not out.exists()
