# TorchRL's MLflow logger: a run per job in the experiment `logger.project`, with its config as parameters and live metrics, tracked in `MLFLOW_TRACKING_URI` (else the run folder's `mlflow.db`); `pip install mlflow`.
defaults: [/schema/logger@_here_, _self_]
backend: mlflow
