"""Reference models no product path needs: the footprint's bounds, the quasi-static press."""
