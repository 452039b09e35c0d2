# Deprecated name of contact=flex, kept for one release: the same backend and keys;
# make_backend logs a warning naming the new one.
defaults:
  - flex
  - _self_
deprecated_name: sponge_outline
