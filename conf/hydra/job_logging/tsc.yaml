# Hydra's default job log, with train.log written by tsc.files.LogFile: whole lines, never through a link.
#   python -m tsc.train hydra/job_logging=stdout   (or any of Hydra's: they write no train.log)
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
  file:
    class: tsc.files.LogFile
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: INFO
  handlers: [console, file]
disable_existing_loggers: false
