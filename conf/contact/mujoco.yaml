# The simulation of record (cpp_rl/contact/mujoco.py): a dm-control composer task, the flex
# sponge (sponge/ group) pressed onto the object's coacd hulls, one simulation per env slot.
# Every reported figure is measured with it: use it to evaluate and plan (22-28 control steps/s
# on one core). The keys below are the simulation's; the other backends read them as it does
# (footprint.yaml and flex.yaml say which).
backend: mujoco
physics_step: 0.002       # s; the discrete integrator is stable here with the default sponge
control_step: 0.02        # s; a whole multiple of physics_step
press: force              # force: the sponge hangs from a plunger pushed along the tool z with
                          # press_force (a wiping robot's force-controlled press); position: the
                          # paper's Eq. 5 press, press_depth into the surface (with max_compression)
press_force: 12.0         # N (press=force), within SPONGE's 1-15 N: the most at which the free ends
                          # of this sponge still touch a flat surface under a moving stroke (at
                          # 15 N they lift); near bowl1's rim it touches 1.8x the position press's
                          # patch (benchmarks/sim/press.py)
press_stroke: 0.03        # the plunger's travel either way of the surface point (m)
press_damping: 100.0      # the plunger's viscous damping (N s/m)
press_depth: 0.003        # press=position: delta of Eq. 5, the commanded press into the surface (m)
normal_radius: 0.04       # tool z = mean surface normal within this radius (m); 0 = point normal
max_compression: 0.012    # press=position: no point of the sponge's bottom pressed deeper (m; 0 =
                          # off, the paper's press); backs off where the surface under it rises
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
