"""The flex sponge: the simulation's own MuJoCo flex solved quasi-statically, two backends.

``contact=flex_solve`` presses the sponge held at each pose into static equilibrium against
the object's coacd hulls, every step from each env slot's last state; ``contact=flex`` reads
each still press of the same model from outline tables built once per object. Both turn the
contacts into pixels by the simulation task's own rule. By what they hold:

- :mod:`~cpp_rl.contact.flex.model`: the flex sponge (node layout, masses, vertex
  interpolation, MuJoCo's elastic force) and the hulls as signed-distance planes;
- :mod:`~cpp_rl.contact.flex.solve`: the batched quasi-static solve (torch): the elastic force
  in closed form, the hulls as a distance grid, damped Newton along the task's approach;
- :mod:`~cpp_rl.contact.flex.kernel`: the same solve in a reduced basis (``basis.npz``)
  compiled, and the outline tables' read (numba);
- :mod:`~cpp_rl.contact.flex.backend`: :class:`~cpp_rl.contact.flex.backend.FlexContact`,
  the backend: handle targets, solve or table read, the pixel rule, the fused press into the
  coverage env (``contact=flex_solve``'s factory);
- :mod:`~cpp_rl.contact.flex.tables`: the outline tables, their build and cache
  (``contact=flex``'s factory).
"""
