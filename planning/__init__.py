"""Pose planning for multi-hole calibration, on top of optcal's model.

``planning.candidates`` finds feasible touches, ``planning.information`` measures what a set
of touches tells about the identifiable parameters, ``planning.design`` chooses K touches per
hole, ``planning.plan`` puts it together (``make_plan``) and writes the plan file.
"""
