"""6D point rows: orientation columns read (Euler or quaternion, sigmas), their errors, the
target frame's rotation identified with the robot, fk's orientation columns."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from optcal.exceptions import DataError
from optcal.files.measurements import parse_measurements

HEADER = "placement,x,y,z,rx,ry,rz,j1,j2,j3,j4,j5,j6"
JOINTS = "37.5,-13.5,31.6,30.4,-51.4,86.3"


def parse(text, robot):
    return parse_measurements(text, robot, file="d.csv")


def test_euler_and_quaternion_rows_give_the_same_rotation(industrial):
    angles = [12.5, -33.0, 141.0]
    w_last = Rotation.from_euler("XYZ", angles, degrees=True).as_quat()
    quat = [float(v) for v in (w_last[3], *w_last[:3])]
    euler = parse(f"{HEADER}\nT,1,2,3,{','.join(map(str, angles))},{JOINTS}\n", industrial)
    text = "placement,x,y,z,qw,qx,qy,qz,j1,j2,j3,j4,j5,j6\n"
    q_meas = parse(text + f"T,1,2,3,{','.join(map(repr, quat))},{JOINTS}\n", industrial)
    expected = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix()
    assert np.abs(euler.rotation[0] - expected).max() < 1e-12
    assert np.abs(q_meas.rotation[0] - expected).max() < 1e-12
    assert euler.has_orientation.tolist() == [True]
    # within 1e-6 of unit length: normalised
    near = [v * (1 + 5e-7) for v in quat]
    again = parse(text + f"T,1,2,3,{','.join(map(repr, near))},{JOINTS}\n", industrial)
    assert np.abs(again.rotation[0] - expected).max() < 1e-12


def test_sigma_columns_are_read(industrial):
    text = (f"{HEADER},sx,sy,sz,srx,sry,srz\nT,1,2,3,0,0,0,{JOINTS},0.01,0.02,0.03,0.001,"
            f"0.002,0.003\nT,4,5,6,,,,{JOINTS},0.01,,,,,\n")
    meas = parse(text, industrial)
    assert meas.sigma[0].tolist() == [0.01, 0.02, 0.03, 0.001, 0.002, 0.003]
    assert meas.sigma[1, 0] == 0.01 and np.isnan(meas.sigma[1, 1:]).all()
    assert meas.has_orientation.tolist() == [True, False]
    sub = meas.subset([1])
    assert not sub.has_orientation.any() and sub.sigma[0, 0] == 0.01


@pytest.mark.parametrize("row, column, words", [
    ("T,1,2,3,10,,30", "ry", "is empty"),
    ("T,1,2,3,10,abc,30", "ry", "not a number"),
    ("T,1,2,3,10,inf,30", "ry", "finite"),
    (",,,,10,20,30", "rx", "needs the point"),
])
def test_bad_euler_cells_name_line_and_column(industrial, row, column, words):
    text = f"{HEADER},hole\nT,1,2,3,0,0,0,{JOINTS},\n{row},{JOINTS},1\n"
    with pytest.raises(DataError) as err:
        parse(text, industrial)
    message = str(err.value)
    assert "d.csv" in message and "line 3" in message and column in message
    assert words in message


def test_bad_quaternions_and_sigmas(industrial):
    text = "placement,x,y,z,qw,qx,qy,qz,j1,j2,j3,j4,j5,j6\n"
    with pytest.raises(DataError, match=r"line 2.*qw.*length"):
        parse(text + f"T,1,2,3,1,0,0,0.01,{JOINTS}\n", industrial)
    both = "placement,x,y,z,rx,ry,rz,qw,qx,qy,qz,j1,j2,j3,j4,j5,j6\n"
    with pytest.raises(DataError, match="once"):
        parse(both + f"T,1,2,3,0,0,0,1,0,0,0,{JOINTS}\n", industrial)
    with pytest.raises(DataError, match=r"line 2.*srx.*positive"):
        parse(f"{HEADER},srx\nT,1,2,3,0,0,0,{JOINTS},-1\n", industrial)
    with pytest.raises(DataError, match=r"line 2.*srx.*without an orientation"):
        parse(f"{HEADER},srx\nT,1,2,3,,,,{JOINTS},0.1\n", industrial)
    with pytest.raises(DataError, match=r"line 1.*'rx'.*'rz' is missing"):
        parse(f"placement,x,y,z,rx,ry,j1,j2,j3,j4,j5,j6\nT,1,2,3,0,0,{JOINTS}\n", industrial)
