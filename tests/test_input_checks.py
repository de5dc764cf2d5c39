"""Reading the user's files: the checks made before any work, and messages that say what to
do (unknown YAML keys, another robot's data file, a file without holes, joint values in
another angle unit)."""

import pytest
import yaml

from optcal.exceptions import DataError
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from tests.conftest import PLATE_PATH, robot_path


def _yaml_with(path, tmp_path, change):
    doc = yaml.safe_load(path.read_text())
    change(doc)
    out = tmp_path / path.name
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


@pytest.mark.parametrize("change, key, hint", [
    (lambda d: d.update(base={"xyz": [0, 0, 0], "rqy": [0, 0, 5]}), "base.rqy", "rpy"),
    (lambda d: d["joints"][1].update(limts=[-90, 90]), "joints[2].limts", "limits"),
    (lambda d: d["tool"].update(axs=[0, 0, 1]), "tool.axs", "axis"),
    (lambda d: d.update(untis={"angle": "rad"}), "untis", "units"),
    (lambda d: d["units"].update(angel="rad"), "units.angel", "angle"),
])
def test_unknown_robot_key_names_the_closest(change, key, hint, tmp_path):
    path = _yaml_with(robot_path("ur5"), tmp_path, change)
    with pytest.raises(DataError) as err:
        load_robot(path)
    assert err.value.key == key
    assert f"key '{key}'" in str(err.value) and f"'{hint}'" in str(err.value)
    assert "column" not in str(err.value)


@pytest.mark.parametrize("change, key, hint", [
    (lambda d: d["placements"]["A"].update(rqy=[0, 0, 5]), "placements.A.rqy", "rpy"),
    (lambda d: d["probe"].update(max_tlt=30), "probe.max_tlt", "max_tilt"),
    (lambda d: d.update(hols={}), "hols", "holes"),
])
def test_unknown_plate_key_names_the_closest(change, key, hint, tmp_path):
    path = _yaml_with(PLATE_PATH, tmp_path, change)
    with pytest.raises(DataError) as err:
        load_plate(path)
    assert err.value.key == key
    assert f"key '{key}'" in str(err.value) and f"'{hint}'" in str(err.value)


def test_yaml_messages_say_key_not_column(tmp_path):
    path = _yaml_with(robot_path("ur5"), tmp_path, lambda d: d["tool"].update(xyz=[1, 2]))
    with pytest.raises(DataError) as err:
        load_robot(path)
    assert "key 'tool.xyz'" in str(err.value) and "column" not in str(err.value)
