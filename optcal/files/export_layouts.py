"""The known instrument-export layouts of ``optcal import-points`` and its default limits (no
numpy here: the command's ``--help`` reads them)."""

from __future__ import annotations

POINT = ("x", "y", "z")
EULER = ("rx", "ry", "rz")
IPA_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
LAYOUTS: dict[str, dict] = {
    "ipa": {"map": {**{a: f"measurement_{a}" for a in POINT + EULER},
                    **{f"s{a}": f"measurement_std_{a}" for a in POINT + EULER},
                    **{j: j for j in IPA_JOINTS}},
            "angle_unit": "rad", "length_unit": "mm", "rotation_unit": "deg",
            "euler": "XYZ"},
}
DEFAULT_MAX_STD_MM = 0.1  # a tracker point this unsure is left out
DEFAULT_MAX_STD_DEG = 0.05
