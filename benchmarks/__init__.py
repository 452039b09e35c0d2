"""The benchmarks of cpp_rl, run from the repository root as
``python -m benchmarks.<folder>.<script>``.

Folders, by purpose:

- ``paper/``: the paper's Tables I and II (``results_table``) and their outputs per contact
  backend (``paper/results/<backend>/``: tables, JSON, path figures).
- ``speed/``: env and training throughput (``throughput``, ``throughput_flex``,
  ``step_parts``, ``train_speed``), the MuJoCo simulation of record (``sim``), and two
  revisions of the code side by side (``revisions``).
- ``calibration/``: the contact backends against the MuJoCo still presses
  (``calibrate_footprint``, ``calibrate_flex``), at path level (``compare_backends``), the
  flex backend's reduced basis (``flex_basis``) and the geometry pipeline's maps
  (``geometry``).
- ``research/``: reference models no product path needs (``quasi_static_press``,
  ``footprint_ceiling``, ``footprint_slab``).
- ``records/``: the JSON (and figures) of record, named after what they measure.

``common`` holds the pieces the scripts share. ``RESULTS.md`` lists every benchmark with its
command, what it measures and its figures of record.
"""
