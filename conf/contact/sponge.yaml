# Deprecated name of contact=flex_solve, kept for one release: the same backend and keys;
# make_backend logs a warning naming the new one.
defaults:
  - flex_solve
  - _self_
deprecated_name: sponge
