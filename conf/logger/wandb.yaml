# wandb, offline by default (runs land in <run dir>/wandb; `wandb sync` uploads them): the
# defaults of LoggerConfig (lgpmarl/config.py).
{}
