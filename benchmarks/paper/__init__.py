"""The paper's Tables I and II in every contact backend, and their outputs (``results/``)."""
