# CSV scalars under <run dir>/logs/scalars/ (torchrl.record.loggers.CSVLogger).
backend: csv
