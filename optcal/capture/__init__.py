"""``optcal capture``: a local web page that guides the operator through a plan touch by touch.

The pieces, each a module:

- ``plan``: the planned touches read from PLAN.csv (placement, hole, touch, joints, stylus
  direction);
- ``readings``: joint readings typed or pasted from a pendant (``,`` ``;`` tab or spaces,
  decimal commas where unambiguous);
- ``checks``: every recorded touch against the others of its hole and placement, first on
  the nominal model, then on a quick fit;
- ``sources``: where readings come from (the page, the simulated true robot, a UR
  controller through ``ur-rtde``);
- ``session``: the state of a capture (recorded readings, flags, DATA.csv written after every
  touch, resume, the identification at the end);
- ``server``: the HTTP server (standard library) with the JSON API and the static page.

The API and what the server refuses: the README, "At the robot".
"""
