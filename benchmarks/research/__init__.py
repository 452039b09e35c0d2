"""Reference models no product path needs: what bounds the footprint model, the quasi-static press."""
