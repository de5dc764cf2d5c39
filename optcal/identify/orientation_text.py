"""The orientation figures of a result (6D rows) as lines for people: the terminal table and
the report share them."""

from __future__ import annotations


def orientation_lines(fit: dict) -> list[str]:
    """The orientation figures of a result's ``fit`` section as lines for people (none
    without 6D rows)."""
    o = (fit or {}).get("orientation")
    if not o:
        return []
    w = o.get("weighting") or {}
    own = [k for k, v in (w.get("rows_sigmas") or {}).items() if v]
    how = (f"rows weighted by {'their own ' + ' and '.join(own) + ' sigmas and ' if own else ''}"
           f"a noise of {w.get('noise_position_mm', 0):.4g} mm and "
           f"{w.get('noise_orientation_deg', 0):.4g} deg per axis beyond them"
           + (" (estimated from the residuals" if w.get("source") == "estimated"
              else " (given"))
    if w.get("orientation_sigma_factor") is not None:
        how += (f"; the orientation weighted as {w['weighted_orientation_deg']:.4g} deg, "
                f"{w['orientation_sigma_factor']:g} times its noise"
                + (", given" if w.get("factor_source") == "given" else
                   ", chosen by the held-out positions" if w.get("choice") else ""))
    how += ")"

    def deg(v):
        return "-" if v is None else f"{v:.4f}"

    lines = [f"orientation of {o.get('rows')} 6D rows: RMS "
             f"{deg(o.get('orientation_rms_before_deg'))} deg -> "
             f"{deg(o.get('orientation_rms_after_deg'))} deg (max "
             f"{deg(o.get('orientation_max_after_deg'))}); {how}"]
    for t in o.get("target_rotation") or []:
        lines.append(f"  target frame relative to the flange ({t['placement']}): rx, ry, rz "
                     + ", ".join(f"{a:.4f}" for a in t["target_rotation_rxyz_deg"]) + " deg")
    adds = o.get("adds")
    if adds:
        only = adds.get("identifiable_only_with_orientation") or []
        u = adds.get("uncertainty") or {}
        alone, both = u.get("positions_only"), u.get("with_orientation")
        spread = ""
        if alone and both:
            spread = (f"; predicted position 1-sigma (workspace mean) "
                      f"{alone['workspace_mean_mm']:.4f} mm from the positions alone, "
                      f"{both['workspace_mean_mm']:.4f} mm with the orientations")
        lines.append("what the orientations add: "
                     + (f"{', '.join(only)} identifiable only with them" if only
                        else "no parameter identifiable only with them")
                     + spread)
    return lines
