# The SPONGE sponge: 10.5 x 6.5 x 2 cm spring-mass flex (MuJoCo flexcomp grid, dim 3),
# top layer pinned to a 0.5 kg handle welded to a mocap body. Stable at a 2 ms step.
name: default
size: [0.105, 0.065, 0.020]  # long edge x, short edge y, height z (metres)
count: [7, 5, 3]             # grid vertices per axis (collision points)
young: 5.0e4                 # Pa (2e4 inverts elements on steep rims)
poisson: 0.2
damping: 0.01
mass: 0.02                   # kg
friction: 0.5                # also set on the target (MuJoCo takes the max)
radius: 0.002                # collision radius of the flex vertices (m)
handle_mass: 0.5
handle_inertia: 2.0e-3
pinned_length: 0.6           # middle fraction of the long edge held by the handle
dof: quadratic               # 3x3x3 interpolation nodes: bends without inverting (full: 1 node a vertex)
touch_margin: 0.002          # contacts this close count as touching, without force (m)
contact_timeconst: 0.005     # s, solref time constant of its contacts (0.02 sinks 2 cm into hulls)
