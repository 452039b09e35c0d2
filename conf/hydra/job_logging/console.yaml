# Logs a person can follow, on stderr, no log files (outputs go to `out`).
version: 1
formatters:
  simple:
    format: "[%(asctime)s][%(name)s][%(levelname)s] %(message)s"
    datefmt: "%H:%M:%S"
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stderr
root:
  level: INFO
  handlers: [console]
loggers:
  trimesh:
    level: WARNING
disable_existing_loggers: false
