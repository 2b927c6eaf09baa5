"""Result files: TUM trajectories (round trip and cross-checked with evo), JSON, TOML and run folders."""

from __future__ import annotations

import json
import tomllib
import typing
from datetime import datetime

import numpy as np
import pytest
from drive_factory import T0_GPS_S, expect_data_error
from evo.core.trajectory import PoseTrajectory3D
from evo.tools.file_interface import read_tum_trajectory_file, write_tum_trajectory_file
from pydantic import BaseModel

from dr_fg.errors import DataError
from dr_fg.frames import rot_zyx
from dr_fg.io.results import make_run_dir, read_tum, write_json, write_toml, write_tum
from dr_fg.pipeline import RunConfig


def trajectory(n: int = 50, seed: int = 11):
    rng = np.random.default_rng(seed)
    t = T0_GPS_S + np.cumsum(rng.uniform(0.01, 0.2, n))
    p = rng.normal(scale=300.0, size=(n, 3))
    R = rot_zyx(rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.4, 1.4, n), rng.uniform(-np.pi, np.pi, n))
    return t, p, R


def test_round_trip(tmp_path):
    t, p, R = trajectory()
    path = tmp_path / "trajectory_joint.tum"
    write_tum(path, t, p, R)
    t2, p2, R2 = read_tum(path)
    np.testing.assert_allclose(t2, t, rtol=0, atol=5e-10)
    np.testing.assert_allclose(p2, p, rtol=0, atol=5e-7)
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-8)


def test_file_layout_and_canonical_sign(tmp_path):
    t, p, R = trajectory(n=200)
    path = tmp_path / "a.tum"
    write_tum(path, t, p, R)
    lines = path.read_text().splitlines()
    assert len(lines) == 200
    fields = [line.split(" ") for line in lines]
    assert all(len(f) == 8 for f in fields)
    assert all(len(f[0].split(".")[1]) == 9 and len(f[1].split(".")[1]) == 6 for f in fields)
    q = np.array([[float(x) for x in f[4:]] for f in fields])
    assert np.all(q[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=2e-9)


def test_evo_reads_our_file_identically(tmp_path):
    t, p, R = trajectory()
    path = tmp_path / "a.tum"
    write_tum(path, t, p, R)
    traj = read_tum_trajectory_file(str(path))
    t2, p2, R2 = read_tum(path)
    np.testing.assert_array_equal(traj.timestamps, t2)
    np.testing.assert_array_equal(traj.positions_xyz, p2)
    R_evo = np.array([pose[:3, :3] for pose in traj.poses_se3])
    np.testing.assert_allclose(R_evo, R2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(R_evo, R, rtol=0, atol=1e-8)


def test_we_read_an_evo_file(tmp_path):
    t, p, R = trajectory(seed=5)
    from scipy.spatial.transform import Rotation

    q_wxyz = np.roll(Rotation.from_matrix(R).as_quat(), 1, axis=1)
    path = tmp_path / "evo.tum"
    write_tum_trajectory_file(str(path), PoseTrajectory3D(p, q_wxyz, t))
    t2, p2, R2 = read_tum(path)
    np.testing.assert_allclose(t2, t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p2, p, rtol=0, atol=1e-6)
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-6)


def test_comments_and_tabs_are_read_and_rows_count_them(tmp_path):
    path = tmp_path / "gt.tum"
    path.write_text("# ground truth\n# t x y z qx qy qz qw\n1.0\t0 0 0 0 0 0 1\n\n2.0 1 2 3 0 0 1 0\n")
    t, p, R = read_tum(path)
    np.testing.assert_array_equal(t, [1.0, 2.0])
    np.testing.assert_array_equal(p[1], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(R[1], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)  # 180 deg about z


@pytest.mark.parametrize(
    ("body", "fragment", "row"),
    [
        ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", "7 fields, expected 8", 3),
        ("1 0 0 0 0 0 0 1\n2 0 0 x 0 0 0 1\n", "column 'z': 'x' is not a number", 3),
        ("1 0 0 0 0 0 0 1\n2 0 nan 0 0 0 0 1\n", "column 'y' is not finite", 3),
        ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 0.9\n", "quaternion norm", 3),
        ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "time does not increase (1.0 then 1.0)", 3),
    ],
)
def test_bad_tum_rows(tmp_path, body, fragment, row):
    path = tmp_path / "bad.tum"
    path.write_text("# header\n" + body)
    with pytest.raises(DataError) as info:
        read_tum(path)
    expect_data_error(info, path, fragment, row=row)


def test_tum_without_poses(tmp_path):
    path = tmp_path / "empty.tum"
    path.write_text("# nothing here\n")
    with pytest.raises(DataError) as info:
        read_tum(path)
    expect_data_error(info, path, "no poses")


def test_write_tum_refuses_bad_input(tmp_path):
    t, p, R = trajectory(n=5)
    with pytest.raises(ValueError, match="not a rotation"):
        write_tum(tmp_path / "a.tum", t, p, R * 1.01)
    with pytest.raises(ValueError, match="NaN"):
        write_tum(tmp_path / "a.tum", t, np.where(np.eye(5, 3) > 0, np.nan, p), R)
    with pytest.raises(ValueError, match="does not increase"):
        write_tum(tmp_path / "a.tum", t[::-1], p, R)
    with pytest.raises(ValueError, match="shapes"):
        write_tum(tmp_path / "a.tum", t, p[:4], R)
    assert not (tmp_path / "a.tum").exists()


def test_write_json_converts_numpy_and_nan(tmp_path):
    path = tmp_path / "metrics.json"
    write_json(
        path,
        {
            "joint": {"error_per_100m_m": np.float64(0.35), "n": np.int64(12), "ok": np.bool_(True)},
            "curve": np.array([1.0, np.nan, np.inf]),
            "counts": np.array([[1, 2], [3, 4]]),
            "missing": float("nan"),
            "tuple": (1, "a", None),
        },
    )
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {
        "joint": {"error_per_100m_m": 0.35, "n": 12, "ok": True},
        "curve": [1.0, None, None],
        "counts": [[1, 2], [3, 4]],
        "missing": None,
        "tuple": [1, "a", None],
    }


def test_write_json_names_what_it_cannot_write(tmp_path):
    with pytest.raises(TypeError, match=r"\$\.a\[1\]: cannot write a set"):
        write_json(tmp_path / "x.json", {"a": [1, {2}]})


def _optional_fields_with_a_default(model, where: str) -> list[str]:
    """Settings that accept None but default to something else, in every nested config of ``model``."""
    found = []
    for name, field in type(model).model_fields.items():
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            found += _optional_fields_with_a_default(value, f"{where}.{name}")
        elif type(None) in typing.get_args(field.annotation) and field.default is not None:
            found.append(f"{where}.{name}")
    return found


def test_no_run_setting_needs_a_null_to_be_written():
    # run.toml leaves None out (TOML has no null), so a setting whose None is not its default would come
    # back as the default when a run is repeated from its run.toml
    assert _optional_fields_with_a_default(RunConfig(), "RunConfig") == []


def test_write_toml_round_trip(tmp_path):
    path = tmp_path / "run.toml"
    write_toml(
        path,
        {
            "method": "joint",
            "window": np.int64(30),
            "sigma": {"speed_mps": np.float32(0.5)},
            "lever_arm_m": np.array([0.0, 0.0, 1.5]),
            "unset": None,
            "out": tmp_path,
        },
    )
    assert tomllib.loads(path.read_text()) == {
        "method": "joint",
        "window": 30,
        "sigma": {"speed_mps": 0.5},
        "lever_arm_m": [0.0, 0.0, 1.5],
        "out": str(tmp_path),
    }


def test_run_dirs_are_timestamped_and_unique(tmp_path):
    stamp = datetime(2026, 3, 4, 5, 6, 7)
    first = make_run_dir(tmp_path / "out", stamp)
    second = make_run_dir(tmp_path / "out", stamp)
    assert first.name == "20260304-050607" and second.name == "20260304-050607-2"
    assert first.is_dir() and second.is_dir() and not any(first.iterdir())
    now = make_run_dir(tmp_path / "out")
    assert datetime.strptime(now.name[:15], "%Y%m%d-%H%M%S") <= datetime.now()
