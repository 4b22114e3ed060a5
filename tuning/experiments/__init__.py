"""The experiments: what the tuner and the rules achieve, measured (not part of the tuner).

Run through ``python -m mi_bandlimit.tuning <command>`` (:mod:`mi_bandlimit.tuning.cli`).
Modules:

* :mod:`.grid` -- ``experiments``: tune the grid of configurations (shaders x geometries x
  parallax mappings) and the geometry transfers, resumably;
* :mod:`.summary` -- one configuration's summary row (best errors at 1x / 2x / 4x, the
  equal-error speed-up over supersampling, the equal-time ratio against Dorn);
* :mod:`.report` -- ``report``: docs/RESULTS.md from the results, with its tables
  (:mod:`.report_tables`) and charts (:mod:`.report_charts`);
* :mod:`.stability` -- ``stability``: where each rule breaks, against the float64 reference
  convolutions of :mod:`.stability_reference`;
* :mod:`.flicker` -- ``flicker``: frame-to-frame flicker of animated shaders.
"""
