# No metrics logging (the progress bar and summary.json remain).
backend: none
