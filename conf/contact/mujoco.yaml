# The simulation of record: dm-control composer task, flex sponge (sponge/ group) pressed onto
# the object's coacd hulls. Every reported figure is measured with this backend.
backend: mujoco
physics_step: 0.002       # s; the discrete integrator is stable here with the default sponge
control_step: 0.02        # s; a whole multiple of physics_step
press_depth: 0.003        # delta of Eq. 5: the commanded press into the surface (m)
normal_radius: 0.04       # tool z = mean surface normal within this radius (m); 0 = point normal
max_compression: 0.012    # press limit: no point of the sponge's bottom pressed deeper (m; 0 = off,
                          # the paper's press); backs off where the surface under the footprint rises
coacd_threshold: 0.05     # concavity threshold of the convex decomposition (cached on disk)
solid_thickness: 0.015    # single-layer surfaces are thickened this much for collision (m)
approach_height: 0.02     # each episode starts this far above the surface, then presses (m)
settle_time: 0.3          # s of pressing before the episode starts
contact_every: 10         # physics steps between contact reads (10: once a control step)
contact_band: 0.004       # raster pixels within this of the contact layer count as touched (m)
max_penetration: 0.01     # guard: a sponge vertex deeper inside the hulls fails the episode (m)
max_inverted_fraction: 0.02  # guard: more than 2% of the sponge's tetrahedra inverted fails ...
max_inversion: 0.5        # ... and so does one turned past -0.5 x its rest volume (0, 0: strict)
max_tracking_error: 0.02  # guard: handle farther from its target (m) ...
max_tracking_angle_deg: 30.0  # ... or turned farther than this fails the episode
max_turn_per_control_deg: 15.0  # the MuJoCo backend splits a larger turn between two poses over
                                # several control steps (the tool turns in place; same path)
solver_iterations: 100
depth_head: null          # footprint backend only: its learned depth of the deepest contact
                          # (null: the fitted curl; shipped: cpp_rl/contact/depth_head.npz; a path)
sponge_basis: shipped      # sponge backend only: reduced basis of its quasi-static solve
                          # (shipped: cpp_rl/contact/sponge_basis.npz; a path; null: full solve)
sponge_iterations: 3      # sponge backend only: Newton steps a control step from the last state
sponge_table: false       # sponge backend only: read the presses from tables of solved presses
                          # (cpp_rl/contact/sponge_table.py, built once per object and cached)
sponge_table_stride: 4    # ... on every 4th pixel centre in u and v
sponge_table_headings: 32 # ... and 32 headings, interpolated trilinearly
sponge_table_iterations: 0 # ... then this many Newton steps at the pose from the state read
sponge_table_outline: 0   # ... or K > 0: outline tables of the contacts (K support points)
